"""Hogwild A3C with a DAgger warm start: the main process of ``colman train``.

The main process owns the shared model and the shared Adam (both in shared memory), the counters, the run's
logs and the checkpoints. It starts W worker processes (:func:`colman.rl.pool.worker_main`) and one validation
process, then reads their reports from a queue: it logs train/*, loss/*, perf/* every ``log_every`` episodes and
val/* per validation round, draws the progress bar, writes checkpoints every ``checkpoint_every`` episodes, on
SIGINT/SIGTERM and at the end (each only when something was learned since the last one), and replaces a worker
that dies (logged): its episode goes back to the ledger (:mod:`colman.rl.counters`) and runs again, and an
episode that has lost its worker 3 times stops the run (:class:`~colman.errors.TrainingError`). A stop (the end,
Ctrl-C, SIGTERM, an error) gives the workers a moment to finish their rollout, then terminates them: a run stops
within seconds at any moment. Serial mode runs the same :class:`~colman.rl.worker.Worker` in this process, with
validation inline.
"""

from __future__ import annotations

import os
import queue as queue_mod
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.multiprocessing as mp
from torch import nn

from colman.config.settings import TrainSettings
from colman.errors import TrainingError
from colman.rl.adapters import copy_weights
from colman.rl.capacity import usable_cpus
from colman.rl.checkpoint import (
    check_encoder,
    load_checkpoint,
    load_model_weights,
    save_checkpoint,
    set_rng_states,
)
from colman.rl.counters import Counters, EpisodeFailures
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

    def episodes(self) -> list[int]:
        """The episode indices in the window (logged with its row: each index of a run appears in one row)."""
        return sorted(r.episode for r in self.rows)


def build_seeded_model(settings: TrainSettings, problem: str = "furnlift") -> nn.Module:
    """The run's initial model, seeded by the run seed (a bad encoder setting fails here, before any run exists)."""
    torch.manual_seed(settings.run.seed)
    return Problem(problem, settings).build_model()


class Trainer:
    """One training run inside an open :class:`~colman.tracking.run.Run`."""

    def __init__(self, settings: TrainSettings, run: Run, *, problem: str = "furnlift", progress: bool = True,
                 model: nn.Module | None = None) -> None:  # fmt: skip
        """``model``: the run's model from :func:`build_seeded_model` (built before the run directory was made)."""
        self.settings, self.run = settings, run
        self.cfg = settings.train
        self.problem = Problem(problem, settings)
        self.model = model if model is not None else build_seeded_model(settings, problem)
        self.batched = self.cfg.trainer == "batched"
        self.optimizer: torch.optim.Optimizer
        if self.batched:  # one process owns the model, on --device (rl/batched.py)
            from colman.rl.batched_policy import make_optimizer, prepare_model, resolve_device

            self.device = resolve_device(self.cfg.device, note=self._note)
            self.model = prepare_model(self.model, self.device)
            self.optimizer = make_optimizer(self.model, self.cfg.lr)
        else:
            self.device = torch.device("cpu")
            self.model.share_memory()
            self.optimizer = SharedAdam(trainable_parameters(self.model), lr=self.cfg.lr)
        start: dict[str, Any] = {"episodes": 0, "agent_steps": 0, "updates": 0}
        self.last_checkpoint: Path | None = None
        if run.resumed and self.last_path.is_file():
            ck = load_checkpoint(self.last_path)
            load_model_weights(self.model, ck["model"], str(self.last_path))
            check_encoder(self.model, ck)
            if ck.get("optimizer") is not None:
                self.optimizer.load_state_dict(ck["optimizer"])
            start = {k: int(ck["counters"].get(k, 0)) for k in start}
            for k in ("next_episode", "pending_episodes"):  # the ledger (checkpoints written before it: none)
                if k in ck["counters"]:
                    start[k] = ck["counters"][k]
            self.last_checkpoint = self.last_path
            set_rng_states(ck["rng"])
            run.rewind(start["episodes"])  # rows a killed job logged after this checkpoint are logged again now
        self.start = start
        self.n_workers = 1 if self.cfg.serial else resolve_workers(self.cfg.workers)
        if self.batched:
            self.n_workers = self.cfg.envs  # one counter slot per environment
        self.ctx = mp.get_context("spawn")
        slots = self.n_workers
        if self.batched:
            from colman.rl.batched import ledger_slots

            slots = ledger_slots(self.cfg.envs, self.cfg.rollout)
        self.counters = Counters(self.ctx, n_slots=slots, start=start)
        self.done = start["episodes"]
        self.window = _Window()
        self.recent: deque[float] = deque(maxlen=100)
        self.next_ckpt = (self.done // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every
        self.progress = TrainProgress(self.cfg.episodes, self.done, enabled=progress)
        self.replaced = 0
        self.failures = EpisodeFailures()
        self._stopping = False
        self.val_rounds: list[dict[str, Any]] = []
        # what the run holds already: a checkpoint of the same counters would hold nothing new
        self._last_snap: dict[str, int] = {k: int(start[k]) for k in ("episodes", "agent_steps", "updates")}

    @staticmethod
    def _note(message: str) -> None:
        print(message, file=sys.stderr)

    @property
    def last_path(self) -> Path:
        return self.run.path("checkpoints", "last.pt")

    # ---- reports -----------------------------------------------------------------------------------------------
    def _on_episode(self, log: EpisodeLog) -> None:
        self.done += 1
        self.window.rows.append(log)
        self.recent.append(float(log.metrics.get("success", 0.0)))
        if self.done % self.cfg.log_every == 0:
            self._log_window()
        self.progress.update(self.done, self.counters.agent_steps, sum(self.recent) / len(self.recent))
        if self.done >= self.next_ckpt and not self._stopping:  # (stopping: the final checkpoint holds it all)
            self.checkpoint()
            self.next_ckpt = (self.done // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every

    def _log_window(self) -> None:
        """Log the means over the episodes since the last train/* row (none: nothing to log).

        Called every ``log_every`` episodes, and when the run ends or is interrupted between two of those, so
        that every training episode is in exactly one row (a resumed run starts a new window after the
        checkpoint's episode count, which is the step of that last row).
        """
        n = len(self.window.rows)
        if n == 0:
            return
        indices = self.window.episodes()
        metrics = self.window.flush()
        metrics["perf/workers"] = float(self.n_workers)
        metrics["perf/agent_steps_total"] = float(self.counters.agent_steps)
        # window: how many episodes the means are over; episodes: their indices (jsonl only)
        self.run.log(self.done, metrics, window=n, episodes=indices)

    def _on_val(self, report: dict[str, Any]) -> None:
        metrics = {f"val/{k}": v for k, v in report["metrics"].items()}
        self.run.log(report["episode"], metrics, val_episodes=report.get("n", 0))
        self.val_rounds.append(report)

    def checkpoint(self) -> Path | None:
        """Write ep<N>.pt and last.pt (atomically) with the current model, optimiser, counters, ledger and RNG states.

        Nothing is written when the run's last checkpoint (or, before any, its start) already holds these counters:
        no episode ended and no update happened since (the periodic checkpoint of the final episode is the
        end-of-run one; a Ctrl-C during start-up has nothing to save). Returns the run's last checkpoint.
        """
        state = self.counters.checkpoint_state()
        snap = {k: state[k] for k in ("episodes", "agent_steps", "updates")}
        if snap == self._last_snap:
            return self.last_checkpoint
        ep = self.run.path("checkpoints", f"ep{snap['episodes']:07d}.pt")
        save_checkpoint(
            [ep, self.last_path],
            model=self.model,
            optimizer=self.optimizer,
            counters=state,
            configs=self.settings,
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
            self.cfg, self.settings.dagger, run_seed=self.settings.run.seed,
            total_episodes=self.cfg.episodes,
        )  # fmt: skip
        val: dict[str, Any] = {}
        try:
            while True:
                log = worker.run_episode()
                if log is None:
                    break
                self._on_episode(log)
                self._validate_inline(val)
        finally:
            env.close()
            if val:
                val["env"].close()

    def _validate_inline(self, val: dict[str, Any]) -> None:
        """Score the model on the val episodes in this process when ``done`` is a multiple of ``val_every``."""
        every = self.cfg.val_every
        if not every or self.done % every != 0:
            return
        if not val:
            size = getattr(self.model, "input_size", None)
            val["env"] = self.problem.make_env("val", 0, size=size)
            val["keys"] = self.problem.eval_keys(val["env"], "val", self.cfg.val_episodes)
            val["policy"] = self.problem.policy(self.problem.build_model())  # on the CPU, batch 1
        copy_weights(val["policy"].model, self.model, trainable_only=False)
        rows = run_episodes(val["env"], val["policy"], val["keys"], seed=self.done)
        self._on_val({"episode": self.done, "metrics": mean_metrics(rows), "n": len(rows)})

    # ---- batched learner ---------------------------------------------------------------------------------------
    def _run_batched(self) -> None:
        from colman.rl.batched import BatchedLearner
        from colman.rl.batched_policy import BatchedPolicy
        from colman.rl.samplers import make_bank

        size = getattr(self.model, "input_size", None)
        n = self.cfg.envs
        envs = make_bank(self.problem, n, self.cfg.samplers, size, self.ctx, note=self._note)
        learner = BatchedLearner(
            envs, BatchedPolicy(self.model, self.device, amp=self.cfg.amp), self.optimizer, self.counters,
            self.cfg, self.settings.dagger, run_seed=self.settings.run.seed,
            total_episodes=self.cfg.episodes,
        )  # fmt: skip
        val: dict[str, Any] = {}
        try:
            while True:
                more, ended = learner.rollout(count=False)
                for e in ended:  # after the update that holds their last steps: a checkpoint here includes it
                    learner.complete(e, self._on_episode)
                    self._validate_inline(val)
                if not more:
                    break
        finally:
            learner.close()
            if val:
                val["env"].close()

    # ---- hogwild pool ------------------------------------------------------------------------------------------
    def _start_process(self, target: Any, args: tuple[Any, ...], name: str) -> Any:
        """Start a child with SIGINT blocked (it inherits the mask, and ignores SIGINT once it runs: a Ctrl-C while
        it imports torch must not print its traceback); a Ctrl-C here is delivered when the mask is restored."""
        p = self.ctx.Process(target=target, args=args, name=name, daemon=True)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            p.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        return p

    def _spawn_worker(self, rank: int, generation: int, q: Any, stop: Any) -> Any:
        args = (rank, generation, self.problem, self.model, self.optimizer, self.counters, q, stop, os.getpid())
        return self._start_process(worker_main, args, f"colman-worker-{rank}")

    def _on_worker_exit(self, rank: int, exitcode: int, start_failures: dict[int, int]) -> None:
        """A worker died: take its episode back (it runs again), or stop the run when that cannot help."""
        lost = self.counters.release(rank)
        if lost is None:
            start_failures[rank] = start_failures.get(rank, 0) + 1
            if start_failures[rank] >= 3:  # it dies before its first episode: replacing it again will not help
                raise TrainingError(
                    f"worker {rank} failed to start 3 times (exit code {exitcode}); see the error above"
                )
            where = "before its first episode"
        else:
            start_failures[rank] = 0
            n = self.failures.record(lost)
            self.run.log(self.done, {"perf/episode_failures": float(n)}, failed_episode=lost, exit_code=exitcode)
            if self.failures.exhausted(lost):
                raise TrainingError(
                    f"episode {lost} made its worker die {n} times (last exit code {exitcode}); the run stops (its "
                    f"progress so far is checkpointed): see the errors above, fix the cause and --resume"
                )
            where = f"in episode {lost} (it runs again)"
        self.replaced += 1
        msg = f"worker {rank} died (exit code {exitcode}) {where}; replaced it"
        self.progress.note(msg)
        self.run.log(self.done, {"perf/workers_replaced": float(self.replaced)}, event=msg)

    def _run_pool(self) -> None:
        q = self.ctx.Queue()
        stop = self.ctx.Event()
        procs: dict[int, Any] = {}
        generation: dict[int, int] = {}
        start_failures: dict[int, int] = {}
        val = None
        try:  # from the first start on: a Ctrl-C while the workers start stops those already started
            for r in range(self.n_workers):
                procs[r], generation[r] = self._spawn_worker(r, 0, q, stop), 0
            if self.cfg.val_every:
                val = self._start_process(
                    validation_main,
                    (self.problem, self.model, self.counters, q, stop, os.getpid(), self.done),
                    "colman-validation",
                )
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
                    self._on_worker_exit(rank, p.exitcode, start_failures)
                    generation[rank] += 1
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
            self._stopping = True
            stop_processes([*procs.values(), *([val] if val is not None else [])], drain=lambda: self._drain(q, 0.0))
            self._drain(q)
            q.close()

    def _drain(self, q: Any, wait: float = 0.05) -> None:
        """Take the reports still queued after the workers stopped (Ctrl-C / SIGTERM): their episodes are counted
        complete in the checkpoint, so they are logged too, not lost."""
        while True:
            try:
                kind, payload = q.get(timeout=wait) if wait > 0 else q.get_nowait()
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
                if self.done < self.cfg.episodes:
                    if self.batched:
                        self._run_batched()
                    elif self.cfg.serial:
                        self._run_serial()
                    else:
                        self._run_pool()
        except (KeyboardInterrupt, TrainingError):  # SIGINT, SIGTERM through open_run: keep what was learned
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


#: Seconds the workers get to finish their rollout when a run stops, before they are terminated.
STOP_GRACE_S = 2.0


def stop_processes(procs: list[Any], grace: float = STOP_GRACE_S, drain: Any = None) -> None:
    """Wait for ``procs`` (told to stop) at most ``grace`` seconds in all, then terminate the rest, then kill.

    One deadline for all of them, not a timeout each: 64 workers busy in a rollout must not take 64 timeouts.
    ``drain`` (called while waiting) empties their report queue: a process that has put reports cannot exit
    before they are read (its queue's feeder flushes them at exit). A worker terminated mid-rollout loses that
    rollout only (its episode was not counted complete, and runs again after a resume).
    """
    deadline = time.monotonic() + grace
    while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
        if drain is not None:
            drain()
        for p in procs:
            if p.is_alive():
                p.join(timeout=0.02)
    alive = [p for p in procs if p.is_alive()]
    for p in alive:
        p.terminate()
    deadline = time.monotonic() + 2.0
    for p in alive:
        p.join(timeout=max(deadline - time.monotonic(), 0.0))
    for p in alive:
        if p.is_alive():
            p.kill()
            p.join(timeout=1.0)


def resolve_workers(workers: int) -> int:
    """The worker count of a hogwild run: ``workers``, or (0) the CPUs this process may use."""
    return int(workers) if workers else usable_cpus()


def train(settings: TrainSettings, run: Run, *, problem: str = "furnlift", progress: bool = True) -> TrainResult:
    """Train (or resume, when ``run.resumed``) and return the final counters and checkpoint."""
    return Trainer(settings, run, problem=problem, progress=progress).train()
