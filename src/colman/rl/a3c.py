"""Hogwild A3C with a DAgger warm start: the main process of ``colman train``.

The main process owns the shared model and the shared Adam (both in shared memory), the counters, the run's
logs and the checkpoints. It starts W worker processes (:func:`colman.rl.pool.worker_main`) and one validation
process, then reads their reports from a queue: it logs train/*, loss/*, perf/* every ``log_every`` episodes and
val/* per validation round, draws the progress bar, writes checkpoints every ``checkpoint_every`` episodes, on
SIGINT/SIGTERM and at the end, and replaces a worker that dies (logged). Serial mode runs the same
:class:`~colman.rl.worker.Worker` in this process, with validation inline.
"""

from __future__ import annotations

import os
import queue as queue_mod
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.multiprocessing as mp
from torch import nn

from colman.config.core import ConfigBase
from colman.rl.adapters import copy_weights
from colman.rl.checkpoint import (
    check_encoder,
    load_checkpoint,
    load_model_weights,
    save_checkpoint,
    set_rng_states,
)
from colman.rl.counters import Counters
from colman.rl.evaluate import mean_metrics, run_episodes
from colman.rl.pool import validation_main, worker_main
from colman.rl.problems import Problem
from colman.rl.progress import TrainProgress
from colman.rl.shared_optim import SharedAdam, trainable_parameters
from colman.rl.worker import EpisodeLog, Worker
from colman.tracking.run import Run


@dataclass
class TrainResult:
    episodes: int
    agent_steps: int
    updates: int
    seconds: float
    checkpoint: Path | None
    workers_replaced: int = 0
    val: list[dict[str, Any]] = field(default_factory=list)


class _Window:
    """Means over the episodes since the last log line."""

    def __init__(self) -> None:
        self.rows: list[EpisodeLog] = []
        self.t0 = time.perf_counter()

    def flush(self) -> dict[str, float]:
        out = {f"train/{k}": v for k, v in mean_metrics([r.metrics for r in self.rows]).items()}
        out.update({f"loss/{k}": v for k, v in mean_metrics([r.losses for r in self.rows]).items()})
        dt = max(time.perf_counter() - self.t0, 1e-9)
        out["perf/agent_steps_per_s"] = sum(r.agent_steps for r in self.rows) / dt
        out["perf/episodes_per_s"] = len(self.rows) / dt
        self.rows, self.t0 = [], time.perf_counter()
        return out


def build_seeded_model(configs: dict[str, ConfigBase], problem: str = "furnlift") -> nn.Module:
    """The run's initial model, seeded by the run seed (a bad encoder setting fails here, before any run exists)."""
    torch.manual_seed(configs["run"].seed)  # type: ignore[attr-defined]
    return Problem(problem, configs).build_model()


class Trainer:
    """One training run inside an open :class:`~colman.tracking.run.Run`."""

    def __init__(self, configs: dict[str, ConfigBase], run: Run, *, problem: str = "furnlift", progress: bool = True,
                 model: nn.Module | None = None) -> None:  # fmt: skip
        """``model``: the run's model from :func:`build_seeded_model` (built before the run directory was made)."""
        self.configs, self.run = configs, run
        self.cfg = configs["train"]
        self.problem = Problem(problem, configs)
        self.model = model if model is not None else build_seeded_model(configs, problem)
        self.model.share_memory()
        self.optimizer = SharedAdam(trainable_parameters(self.model), lr=self.cfg.lr)  # type: ignore[attr-defined]
        start = {"episodes": 0, "agent_steps": 0, "updates": 0}
        if run.resumed and self.last_path.is_file():
            ck = load_checkpoint(self.last_path)
            load_model_weights(self.model, ck["model"], str(self.last_path))
            check_encoder(self.model, ck)
            if ck.get("optimizer") is not None:
                self.optimizer.load_state_dict(ck["optimizer"])
            start = {k: int(ck["counters"].get(k, 0)) for k in start}
            set_rng_states(ck["rng"])
            run.rewind(start["episodes"])  # rows a killed job logged after this checkpoint are logged again now
        self.start = start
        self.n_workers = 1 if self.cfg.serial else (self.cfg.workers or os.cpu_count() or 1)  # type: ignore[attr-defined]
        self.ctx = mp.get_context("spawn")
        self.counters = Counters(self.ctx, n_slots=self.n_workers, start=start)
        self.done = start["episodes"]
        self.window = _Window()
        self.recent: deque[float] = deque(maxlen=100)
        self.next_ckpt = (self.done // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every  # type: ignore[attr-defined]
        self.progress = TrainProgress(self.cfg.episodes, self.done, enabled=progress)  # type: ignore[attr-defined]
        self.replaced = 0
        self.val_rounds: list[dict[str, Any]] = []
        self.last_checkpoint: Path | None = None
        self._last_snap: dict[str, int] = {}

    @property
    def last_path(self) -> Path:
        return self.run.path("checkpoints", "last.pt")

    # ---- reports -----------------------------------------------------------------------------------------------
    def _on_episode(self, log: EpisodeLog) -> None:
        self.done += 1
        self.window.rows.append(log)
        self.recent.append(float(log.metrics.get("success", 0.0)))
        if self.done % self.cfg.log_every == 0:  # type: ignore[attr-defined]
            self._log_window()
        self.progress.update(self.done, self.counters.agent_steps, sum(self.recent) / len(self.recent))
        if self.done >= self.next_ckpt:
            self.checkpoint()
            self.next_ckpt = (self.done // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every  # type: ignore[attr-defined]

    def _log_window(self) -> None:
        """Log the means over the episodes since the last train/* row (none: nothing to log).

        Called every ``log_every`` episodes, and when the run ends or is interrupted between two of those, so
        that every training episode is in exactly one row (a resumed run starts a new window after the
        checkpoint's episode count, which is the step of that last row).
        """
        n = len(self.window.rows)
        if n == 0:
            return
        metrics = self.window.flush()
        metrics["perf/workers"] = float(self.n_workers)
        metrics["perf/agent_steps_total"] = float(self.counters.agent_steps)
        self.run.log(self.done, metrics, window=n)  # window: how many episodes the means are over (jsonl only)

    def _on_val(self, report: dict[str, Any]) -> None:
        metrics = {f"val/{k}": v for k, v in report["metrics"].items()}
        self.run.log(report["episode"], metrics, val_episodes=report.get("n", 0))
        self.val_rounds.append(report)

    def checkpoint(self) -> Path:
        """Write ep<N>.pt and last.pt (atomically) with the current model, optimiser, counters and RNG states.

        Nothing is written when the last checkpoint already holds these counters (the periodic checkpoint of the
        final episode is the end-of-run one): no update happened since, so it would be the same file again.
        """
        snap = self.counters.snapshot()
        if self.last_checkpoint is not None and snap == self._last_snap:
            return self.last_checkpoint
        ep = self.run.path("checkpoints", f"ep{snap['episodes']:07d}.pt")
        save_checkpoint(
            [ep, self.last_path],
            model=self.model,
            optimizer=self.optimizer,
            counters=snap,
            configs=self.configs,
            problem=self.problem.name,
        )
        self.run.log(snap["episodes"], {"perf/checkpoint": 1.0}, checkpoint=str(ep.name))
        self.last_checkpoint, self._last_snap = ep, snap
        return ep

    # ---- serial mode -------------------------------------------------------------------------------------------
    def _run_serial(self) -> None:
        size = getattr(self.model, "input_size", None)
        env = self.problem.make_env("train", 0, size=size)
        worker = Worker(
            0, env, self.problem.policy(self.problem.build_model()), self.model, self.optimizer, self.counters,
            self.cfg, self.configs["dagger"], run_seed=self.configs["run"].seed,  # type: ignore[arg-type, attr-defined]
            total_episodes=self.cfg.episodes,  # type: ignore[attr-defined]
        )  # fmt: skip
        val_env, val_keys, val_policy = None, None, None
        every = self.cfg.val_every  # type: ignore[attr-defined]
        try:
            while True:
                log = worker.run_episode()
                if log is None:
                    break
                self._on_episode(log)
                if every and self.done % every == 0:
                    if val_env is None:
                        val_env = self.problem.make_env("val", 0, size=size)
                        val_keys = self.problem.eval_keys(val_env, "val", self.cfg.val_episodes)  # type: ignore[attr-defined]
                        val_policy = self.problem.policy(self.problem.build_model())
                    assert val_policy is not None and val_keys is not None
                    copy_weights(val_policy.model, self.model, trainable_only=False)
                    rows = run_episodes(val_env, val_policy, val_keys, seed=self.done)
                    self._on_val({"episode": self.done, "metrics": mean_metrics(rows), "n": len(rows)})
        finally:
            env.close()
            if val_env is not None:
                val_env.close()

    # ---- hogwild pool ------------------------------------------------------------------------------------------
    def _spawn_worker(self, rank: int, generation: int, q: Any, stop: Any) -> Any:
        p = self.ctx.Process(
            target=worker_main,
            args=(rank, generation, self.problem, self.model, self.optimizer, self.counters, q, stop, os.getpid()),
            name=f"colman-worker-{rank}",
            daemon=True,
        )
        p.start()
        return p

    def _run_pool(self) -> None:
        q = self.ctx.Queue()
        stop = self.ctx.Event()
        procs = {r: self._spawn_worker(r, 0, q, stop) for r in range(self.n_workers)}
        generation = dict.fromkeys(procs, 0)
        failures: dict[int, int] = {}
        val = None
        if self.cfg.val_every:  # type: ignore[attr-defined]
            val = self.ctx.Process(
                target=validation_main,
                args=(self.problem, self.model, self.counters, q, stop, os.getpid(), self.done),
                name="colman-validation",
                daemon=True,
            )
            val.start()
        try:
            while True:
                try:
                    kind, payload = q.get(timeout=0.25)
                except queue_mod.Empty:
                    kind, payload = None, None
                if kind == "episode":
                    self._on_episode(EpisodeLog(**payload))
                elif kind == "val":
                    self._on_val(payload)
                elif kind == "error":
                    self.progress.note(f"worker {payload['worker']} failed:\n{payload['traceback']}")
                    self.run.log(self.done, {"perf/worker_errors": 1.0}, error=payload["traceback"][-2000:])
                for rank, p in list(procs.items()):
                    if p.exitcode is None or p.exitcode == 0:
                        continue
                    lost = self.counters.release(rank)
                    generation[rank] += 1
                    failures[rank] = failures.get(rank, 0) + 1 if lost is None else 0
                    if failures[rank] >= 3:  # it dies before its first episode: replacing it again will not help
                        raise RuntimeError(f"worker {rank} failed to start 3 times (exit code {p.exitcode}); see above")
                    self.replaced += 1
                    msg = f"worker {rank} died (exit code {p.exitcode}) in episode {lost}; replaced it"
                    self.progress.note(msg)
                    self.run.log(self.done, {"perf/workers_replaced": float(self.replaced)}, event=msg)
                    procs[rank] = self._spawn_worker(rank, generation[rank], q, stop)
                if kind is None and all(p.exitcode == 0 for p in procs.values()):
                    break  # every worker found no episode left to claim, and the queue is drained
            if val is not None:  # let a validation round that is due finish
                deadline = time.time() + 600
                while val.is_alive() and time.time() < deadline:
                    try:
                        kind, payload = q.get(timeout=0.25)
                    except queue_mod.Empty:
                        continue
                    if kind == "val":
                        self._on_val(payload)
        finally:
            stop.set()
            for p in [*procs.values(), *([val] if val is not None else [])]:
                p.join(timeout=10)
                if p.is_alive():
                    p.terminate()
                    p.join(timeout=5)
            self._drain(q)
            q.close()

    def _drain(self, q: Any) -> None:
        """Take the reports still queued after the workers stopped (Ctrl-C / SIGTERM): their episodes are counted
        complete in the checkpoint, so they are logged too, not lost."""
        while True:
            try:
                kind, payload = q.get(timeout=0.05)
            except queue_mod.Empty:
                return
            except Exception:  # a report torn by a terminated process: nothing more can be read
                return
            if kind == "episode":
                self._on_episode(EpisodeLog(**payload))
            elif kind == "val":
                self._on_val(payload)

    # ---- entry -------------------------------------------------------------------------------------------------
    def train(self) -> TrainResult:
        t0 = time.perf_counter()
        self.run.log(
            self.done, {"perf/workers": float(self.n_workers)}, event="start" if not self.run.resumed else "resume"
        )
        try:
            with self.progress:
                if self.done < self.cfg.episodes:  # type: ignore[attr-defined]
                    if self.cfg.serial:  # type: ignore[attr-defined]
                        self._run_serial()
                    else:
                        self._run_pool()
        except KeyboardInterrupt:  # SIGINT, and SIGTERM through open_run: keep what was learned
            self._log_window()
            self.checkpoint()
            raise
        self._log_window()
        ckpt = self.checkpoint()
        snap = self.counters.snapshot()
        return TrainResult(
            episodes=snap["episodes"],
            agent_steps=snap["agent_steps"],
            updates=snap["updates"],
            seconds=time.perf_counter() - t0,
            checkpoint=ckpt,
            workers_replaced=self.replaced,
            val=self.val_rounds,
        )


def train(configs: dict[str, ConfigBase], run: Run, *, problem: str = "furnlift", progress: bool = True) -> TrainResult:
    """Train (or resume, when ``run.resumed``) and return the final counters and checkpoint."""
    return Trainer(configs, run, problem=problem, progress=progress).train()
