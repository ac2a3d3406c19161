"""One rank of ``colman train --distributed``: lockstep rounds of rollouts, one gradient all-reduce, one Adam step.

A round, on every rank (read top to bottom in :meth:`DistributedTrainer._round`):

1. each of the rank's environments runs one rollout with the trainer's own :class:`~colman.rl.worker.Worker`
   (the hogwild pool's rollout, DAgger and losses, unchanged); its optimiser is a stand-in whose ``step()`` only
   says "my gradient is on the rank model", and its gradient is added to the round's flat buffer;
2. one all-reduce (SUM) of [gradients | which parameters got one | rollouts, work left, stop | episodes and
   agent-steps per rank]: every rank learns the same totals;
3. every rank divides by the number of rollouts, clips the inf-norm of that mean and steps its own Adam. The ranks
   start from rank 0's weights and optimiser state and apply identical updates, so their weights stay identical;
4. episode logs go to rank 0 (gathered only in rounds where an episode ended), which logs train/*, loss/*, perf/*,
   validates (a process, as the hogwild pool does; inline with ``--serial``) and writes checkpoints.

Where this departs from the hogwild pool, on purpose: the gradient is clipped after averaging, not per rollout, so
an update equals one on the concatenated batch of the round's rollouts (the mean rollout loss), as DDP does. Each
rank claims the episodes base + rank + world * j (j = 0, 1, ...), so an episode index is still roughly "episodes
so far" (the DAgger schedule reads it) and every rank plays different episodes; FurnLift ranks also get their own
shard of the training scenes. SIGINT/SIGTERM on any rank stop every rank at the end of the same round, and rank 0
checkpoints that state.
"""

from __future__ import annotations

import os
import queue as queue_mod
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict
from typing import Any

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch import nn

from colman.config.settings import TrainSettings
from colman.rl.a3c import TrainResult, _Window
from colman.rl.adapters import copy_weights
from colman.rl.checkpoint import (
    check_encoder,
    load_checkpoint,
    load_model_weights,
    save_checkpoint,
    set_rng_states,
    trainable_state_dict,
)
from colman.rl.counters import Counters
from colman.rl.distributed import Group, scene_shard
from colman.rl.distributed_sync import GradientReady, GradientSync, RankCounters, RoundTotals, stop_flag
from colman.rl.evaluate import mean_metrics, run_episodes
from colman.rl.problems import Problem
from colman.rl.progress import TrainProgress
from colman.rl.shared_optim import SharedAdam, trainable_parameters
from colman.rl.worker import EpisodeLog, Worker
from colman.tracking.run import Interrupted, Run


class DistributedTrainer:
    """One rank's part of a synchronous data-parallel run; ``run`` is the open run on rank 0, None elsewhere."""

    def __init__(
        self,
        settings: TrainSettings,
        group: Group,
        run: Run | None,
        *,
        progress: bool = True,
        on_update: Callable[[int, nn.Module], None] | None = None,
    ) -> None:
        self.settings, self.group, self.run, self.on_update = settings, group, run, on_update
        self.cfg = settings.train
        self.rank, self.world = group.rank, group.world
        self.seed = settings.run.seed
        self.problem = Problem(self.cfg.problem, settings)
        torch.manual_seed(self.seed)
        self.model = self.problem.build_model()
        self.params = trainable_parameters(self.model)
        self.optimizer = SharedAdam(self.params, lr=self.cfg.lr)
        self.n_envs = 1 if self.cfg.serial else max(int(self.cfg.workers), 1)
        self._start()  # rank 0's weights, optimiser state and counters on every rank
        self.sync = GradientSync(self.params, self.world, group.device)
        self.ready = GradientReady()
        self.workers: list[Worker] = []
        self.updates_since, self.sync_s, self.rollout_s = 0, 0.0, 0.0
        self.checkpoint_path = None
        self.val_rounds: list[dict[str, Any]] = []
        if self.rank == 0:
            self.model.share_memory()  # the validation process reads the live weights
            self.ctx = mp.get_context("spawn")
            start = {"episodes": self.done, "agent_steps": self.agent_steps, "updates": self.updates}
            self.counters = Counters(self.ctx, start=start)  # the whole group's, for validation and checkpoints
            self.window = _Window()
            self.recent: deque[float] = deque(maxlen=100)
            every = self.cfg.checkpoint_every
            self.next_ckpt = (self.done // every + 1) * every
            self.progress = TrainProgress(self.cfg.episodes, self.done, enabled=progress)

    # ---- start: every rank from rank 0's state ---------------------------------------------------------------
    @property
    def last_path(self) -> Any:
        assert self.run is not None
        return self.run.path("checkpoints", "last.pt")

    def _rank0_state(self) -> dict[str, Any]:
        assert self.run is not None
        counters, ranks = {"episodes": 0, "agent_steps": 0, "updates": 0}, None
        if self.run.resumed and self.last_path.is_file():
            ck = load_checkpoint(self.last_path)
            load_model_weights(self.model, ck["model"], str(self.last_path))
            check_encoder(self.model, ck)
            if ck.get("optimizer") is not None:
                self.optimizer.load_state_dict(ck["optimizer"])
            set_rng_states(ck["rng"])
            counters = {k: int(ck["counters"].get(k, 0)) for k in counters}
            ranks = ck.get("distributed")
            self.run.rewind(counters["episodes"])  # rows a killed job logged after this checkpoint come again
        return {
            "model": trainable_state_dict(self.model),
            "optimizer": self.optimizer.state_dict(),
            "counters": counters,
            "ranks": ranks,
        }

    def _start(self) -> None:
        state = self.group.share(self._rank0_state if self.rank == 0 else None)
        if self.rank != 0:
            load_model_weights(self.model, state["model"], "rank 0's broadcast")
            self.optimizer.load_state_dict(state["optimizer"])
        c, info = state["counters"], state["ranks"]
        self.agent_steps, self.updates = c["agent_steps"], c["updates"]
        if info is not None and int(info["world_size"]) == self.world:  # same group size: each rank continues
            self.base, self.rank_episodes = int(info["base"]), [int(x) for x in info["rank_episodes"]]
        else:  # a new run, a hogwild checkpoint, or another group size: the remaining episodes are dealt anew
            self.base, self.rank_episodes = c["episodes"], [0] * self.world
            if info is not None and self.rank == 0:
                print(
                    f"the group has {self.world} ranks, the checkpoint {info['world_size']}: episodes dealt anew",
                    file=sys.stderr,
                )
        self.done = self.base + sum(self.rank_episodes)
        self.rank_counters = RankCounters(
            self.rank, self.world, base=self.base, completed=self.rank_episodes[self.rank]
        )
        if self.on_update is not None:
            self.on_update(0, self.model)

    def _make_workers(self) -> None:
        settings = self.settings
        if self.problem.name == "furnlift":  # this rank's shard of the training scenes
            from colman.tasks.scenes import resolve_scenes

            task = settings.task
            shard = scene_shard(resolve_scenes(task.scenes), self.rank, self.world)
            settings = settings.replace(task=task.replace(scenes=",".join(shard)))
        problem = Problem(self.problem.name, settings)
        train = self.cfg.replace(grad_clip=0.0)  # clipping happens after the all-reduce, on the mean
        torch.manual_seed(self.seed * 1000 + self.rank)  # rank-own streams (episodes are seeded by their index)
        for i in range(self.n_envs):
            wid = self.rank * self.n_envs + i
            local = problem.policy(problem.build_model())
            env = problem.make_env("train", wid, size=getattr(local.model, "input_size", None))
            self.workers.append(
                Worker(
                    wid,
                    env,
                    local,
                    self.model,
                    self.ready,
                    self.rank_counters,
                    train,
                    self.settings.dagger,
                    run_seed=self.seed,
                    total_episodes=self.cfg.episodes,
                )  # fmt: skip
            )

    # ---- one round ---------------------------------------------------------------------------------------------
    def _round(self, stop: bool, idle: set[int]) -> RoundTotals:
        self.sync.reset()
        logs: list[EpisodeLog] = []
        working = False
        t0 = time.perf_counter()
        for i, worker in enumerate(self.workers):
            if stop or i in idle:
                continue
            self.ready.ready = False
            more, log = worker.rollout()
            if not more:
                idle.add(i)
                continue
            working = True
            if self.ready.ready:
                self.sync.add_gradients()
            if log is not None:
                logs.append(log)
        self.rollout_s += time.perf_counter() - t0
        totals = self.sync.reduce(
            rank=self.rank, working=working, stop=stop, episodes=len(logs), agent_steps=sum(x.agent_steps for x in logs)
        )
        self.sync_s += totals.seconds
        if totals.rollouts > 0:
            self.sync.apply_mean(totals.rollouts)
            if self.cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(self.params, self.cfg.grad_clip, norm_type=float("inf"))
            self.optimizer.step()
            self.updates += 1
            self.updates_since += 1
            if self.on_update is not None:
                self.on_update(self.updates, self.model)
        for r in range(self.world):
            self.rank_episodes[r] += totals.episodes[r]
        self.agent_steps += sum(totals.agent_steps)
        self.done += sum(totals.episodes)
        if sum(totals.episodes) > 0:  # every rank knows, so every rank takes part in the gather
            parts: list[Any] | None = [None] * self.world if self.rank == 0 else None
            dist.gather_object([asdict(x) for x in logs], parts, dst=0, group=self.group.cpu)
            if self.rank == 0:
                assert parts is not None
                self._report([EpisodeLog(**d) for part in parts for d in part], totals)
        elif self.rank == 0:
            self._report([], totals)
        return totals

    # ---- rank 0: logs, validation, checkpoints ------------------------------------------------------------------
    def _report(self, logs: list[EpisodeLog], totals: RoundTotals) -> None:
        if totals.rollouts > 0:
            self.counters.add_update()
        every = self.cfg.log_every
        for log in logs:
            n = self.counters.complete(log.agent_steps)
            self.window.rows.append(log)
            self.recent.append(float(log.metrics.get("success", 0.0)))
            if n % every == 0:
                metrics = self.window.flush()
                metrics.update(self._perf())
                self.run.log(n, metrics)  # type: ignore[union-attr]
        self.progress.update(self.done, self.agent_steps, sum(self.recent) / max(len(self.recent), 1))
        if self.done >= self.next_ckpt:
            self.checkpoint()
            self.next_ckpt = (self.done // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every
        self._validate()

    def _perf(self) -> dict[str, float]:
        n = max(self.updates_since, 1)
        out = {
            "perf/ranks": float(self.world),
            "perf/workers": float(self.world * self.n_envs),
            "perf/agent_steps_total": float(self.agent_steps),
            "perf/updates": float(self.updates),
            "perf/rollout_ms": 1000.0 * self.rollout_s / n,  # rank 0's rollouts per update
            "perf/sync_ms": 1000.0 * self.sync_s / n,  # the all-reduce, waiting for the slowest rank included
        }
        self.updates_since, self.sync_s, self.rollout_s = 0, 0.0, 0.0
        return out

    def checkpoint(self) -> Any:
        """ep<N>.pt and last.pt with the model, optimiser, the group's counters and each rank's episode count."""
        assert self.run is not None
        counters = {"episodes": self.done, "agent_steps": self.agent_steps, "updates": self.updates}
        ep = self.run.path("checkpoints", f"ep{self.done:07d}.pt")
        ranks = {"world_size": self.world, "base": self.base, "rank_episodes": list(self.rank_episodes)}
        save_checkpoint(
            [ep, self.last_path], model=self.model, optimizer=self.optimizer, counters=counters,
            configs=self.settings, problem=self.problem.name, extra={"distributed": ranks},
        )  # fmt: skip
        self.run.log(self.done, {"perf/checkpoint": 1.0}, checkpoint=ep.name)
        self.checkpoint_path = ep
        return ep

    def _start_validation(self) -> None:
        self.val_proc, self.val_queue, self.val_stop = None, None, None
        self.val_inline: dict[str, Any] | None = None
        self.val_next = (self.done // self.cfg.val_every + 1) * self.cfg.val_every if self.cfg.val_every else None
        if not self.cfg.val_every or self.cfg.serial:
            return
        from colman.rl.pool import validation_main

        self.val_queue, self.val_stop = self.ctx.Queue(), self.ctx.Event()
        self.val_proc = self.ctx.Process(
            target=validation_main,
            args=(self.problem, self.model, self.counters, self.val_queue, self.val_stop, os.getpid(), self.done),
            name="colman-validation",
            daemon=True,
        )
        self.val_proc.start()

    def _on_val(self, report: dict[str, Any]) -> None:
        metrics = {f"val/{k}": v for k, v in report["metrics"].items()}
        self.run.log(report["episode"], metrics, val_episodes=report.get("n", 0))  # type: ignore[union-attr]
        self.val_rounds.append(report)

    def _validate(self, *, final: bool = False) -> None:
        """Serial: score inline when a val_every boundary is crossed. Process: take its reports off the queue."""
        if self.val_queue is not None:
            deadline = time.time() + (600 if final else 0)
            while True:
                try:
                    kind, payload = self.val_queue.get(timeout=0.25 if final else 0.001)
                except queue_mod.Empty:
                    if not final or self.val_proc is None or not self.val_proc.is_alive() or time.time() > deadline:
                        return
                    continue
                if kind == "val":
                    self._on_val(payload)
                elif kind == "error":
                    self.progress.note(f"validation failed:\n{payload['traceback']}")
        while self.val_next is not None and self.val_proc is None and self.done >= self.val_next:
            if self.val_inline is None:
                size = getattr(self.model, "input_size", None)
                env = self.problem.make_env("val", 0, size=size)
                keys = self.problem.eval_keys(env, "val", self.cfg.val_episodes)
                self.val_inline = {"env": env, "keys": keys, "policy": self.problem.policy(self.problem.build_model())}
            v = self.val_inline
            copy_weights(v["policy"].model, self.model, trainable_only=False)
            rows = run_episodes(v["env"], v["policy"], v["keys"], seed=self.val_next)
            self._on_val({"episode": self.val_next, "metrics": mean_metrics(rows), "n": len(rows)})
            self.val_next += self.cfg.val_every

    # ---- entry ---------------------------------------------------------------------------------------------------
    def train(self) -> TrainResult:
        t0, steps0 = time.perf_counter(), self.agent_steps
        stopped = False
        if self.rank == 0:
            assert self.run is not None
            self.run.log(self.done, {"perf/ranks": float(self.world)}, event="resume" if self.run.resumed else "start")
            self._start_validation()
        self._make_workers()
        idle: set[int] = set()
        try:
            with stop_flag() as flag, self.progress if self.rank == 0 else _nothing():
                while self.done < self.cfg.episodes:
                    totals = self._round(flag["stop"], idle)
                    if totals.stop:
                        stopped = True
                        break
                    if not totals.working:
                        break
                if self.rank == 0:
                    self._validate(final=True)
        except Exception:
            if self.rank == 0:  # the model holds the last update the whole group applied: keep it
                try:
                    self.checkpoint()
                    self.progress.note(
                        f"training failed at episode {self.done} (on this rank or another: see every rank's log); "
                        f"checkpoint written, continue with --resume {self.run.name}"  # type: ignore[union-attr]
                    )
                except Exception:  # pragma: no cover - do not hide the first error
                    pass
            raise
        finally:
            for w in self.workers:
                w.env.close()
            if self.rank == 0:
                if self.val_stop is not None:
                    self.val_stop.set()
                if self.val_proc is not None:
                    self.val_proc.join(timeout=10)
                    if self.val_proc.is_alive():
                        self.val_proc.terminate()
                if self.val_inline is not None:
                    self.val_inline["env"].close()
        ckpt = None
        if self.rank == 0:
            seconds = time.perf_counter() - t0
            steps = self.agent_steps - steps0
            assert self.run is not None
            self.run.log(self.done, {"perf/run_seconds": seconds, "perf/run_agent_steps_per_s": steps / seconds})
            ckpt = self.checkpoint()
        self.group.barrier()  # nobody leaves before rank 0's checkpoint is on disk
        if stopped:
            if self.rank == 0:
                self.progress.note(f"stopped by a signal at episode {self.done}: checkpoint {ckpt} written (--resume)")
            raise Interrupted(f"stopped by a signal at episode {self.done}; checkpoint written")
        return TrainResult(
            episodes=self.done, agent_steps=self.agent_steps, updates=self.updates,
            seconds=time.perf_counter() - t0, checkpoint=ckpt, val=self.val_rounds,
        )  # fmt: skip


@contextmanager
def _nothing() -> Iterator[None]:
    yield
