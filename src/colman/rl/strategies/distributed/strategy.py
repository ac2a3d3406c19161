"""The distributed strategy (``--distributed``): the batched learner on every torch.distributed rank.

Every rank runs :class:`~colman.rl.strategies.batched.learner.BatchedLearner` on ``--envs`` environments of its
own (its own episodes ``base + rank + world * j``, its own sampling stream and, on FurnLift, its own shard of the training
scenes). An update, on every rank (read top to bottom in :meth:`Distributed.run`):

1. the rank's rollout and its loss, the sum of its segments' losses, and the backward (a rank without episodes
   left only takes part in the collective, with no gradient);
2. one all-reduce (SUM) of [gradients | which parameters got one | had a gradient, had a rollout, stop]
   (:class:`~colman.rl.strategies.distributed.sync.GradientAllReduce`): the sum is the gradient of the loss of the
   concatenated batch of all ranks' environments, so N ranks with E environments each take the step that one
   process would take on the N x E batch;
3. the inf-norm clip of that sum and one Adam step, the same on every rank: the ranks start from rank 0's weights
   and optimiser state and stay identical;
4. the episodes that ended go to every rank (one ``all_gather_object`` with each rank's ledger); the loop on
   rank 0 logs them, validates (inline, on the CPU) and writes checkpoints with every rank's ledger.

SIGINT/SIGTERM on any rank stop every rank at the end of the same update; rank 0 checkpoints that state, and no
rank exits before that checkpoint is on disk.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict
from typing import Any

import torch
import torch.distributed as dist
from torch import nn

from colman.config.settings import TrainSettings
from colman.rl.checkpoint import load_model_weights, trainable_state_dict
from colman.rl.counters import Counters, EpisodeLog
from colman.rl.maths.gradients import clip_grad_inf_norm_
from colman.rl.problems import Problem
from colman.rl.strategies.batched.learner import ledger_slots
from colman.rl.strategies.batched.policy import amp_note, make_optimizer, prepare_model, resolve_device
from colman.rl.strategies.batched.ppo import steps_per_rollout
from colman.rl.strategies.batched.strategy import Batched
from colman.rl.strategies.distributed.launch import scene_shard
from colman.rl.strategies.distributed.sync import GradientAllReduce, RankLedger, stop_flag
from colman.rl.strategy import Reporter, Restore, StrategyBase
from colman.scenes import resolve_scenes
from colman.tracking.run import Interrupted


def _on_cpu(x: Any) -> Any:
    """``x`` with every tensor moved to the CPU (what rank 0 sends: a CUDA tensor must not be pickled)."""
    if isinstance(x, torch.Tensor):
        return x.detach().cpu()
    if isinstance(x, dict):
        return {k: _on_cpu(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return type(x)(_on_cpu(v) for v in x)
    return x


class Distributed(StrategyBase):
    name = "distributed"
    checkpoint_on_error = True

    def __init__(
        self, settings: TrainSettings, problem: Problem, report: Reporter, *, group: Any, on_update: Any = None,
        record: bool = False,
    ) -> None:  # fmt: skip
        super().__init__(settings, problem, report)
        if group is None:
            raise ValueError(
                "the distributed strategy needs the process group (colman.rl.strategies.distributed.launch)"
            )
        self.group, self.on_update, self.record = group, on_update, record
        self.rank, self.world = group.rank, group.world
        self.batched = Batched(settings, problem, report)  # the learner's construction and the device rules
        self.updates_since, self.sync_s, self.rollout_s = 0, 0.0, 0.0

    def setup(self, model: nn.Module) -> tuple[nn.Module, Any]:
        device = resolve_device(self.cfg.device, note=self.report.note if self.rank == 0 else None)
        if device.type == "cuda":  # one GPU per rank on a node
            device = torch.device("cuda", self.group.launch.local_rank % max(torch.cuda.device_count(), 1))
        self.device = self.batched.device = device
        if self.rank == 0 and (amp := amp_note(device, self.cfg.amp)) is not None:
            self.report.note(amp)
        model = prepare_model(model, device)
        self.params = [p for p in model.parameters() if p.requires_grad]
        # the collective's buffer lives where the backend reduces: the GPU under NCCL, the CPU under gloo
        self.sync = GradientAllReduce(self.params, self.group.device)
        self.workers = self.world * self.cfg.envs
        self.model, self.optimizer = model, make_optimizer(model, self.cfg.lr)
        self.batched.model, self.batched.optimizer = self.model, self.optimizer  # (the learner's construction)
        return self.model, self.optimizer

    # ---- start: every rank from rank 0's state ---------------------------------------------------------------
    def start(self, restore: Restore) -> dict[str, Any]:
        def rank0() -> dict[str, Any]:  # a ColmanError here (a replaced CLIP file ...) is raised on every rank
            start, ck = restore()
            return {
                "model": _on_cpu(trainable_state_dict(self.model)),
                "optimizer": _on_cpu(self.optimizer.state_dict()),
                "counters": {k: int(start[k]) for k in ("episodes", "agent_steps", "updates")},
                "ranks": None if ck is None else ck.get("distributed"),
            }

        state = self.group.share(rank0 if self.rank == 0 else None)
        if self.rank != 0:
            load_model_weights(self.model, state["model"], "rank 0's broadcast")
            self.optimizer.load_state_dict(state["optimizer"])
        c, info = state["counters"], state["ranks"]
        if info is not None and int(info["world_size"]) == self.world:  # same group size: each rank continues
            self.base = int(info["base"])
            self.rank_episodes = [int(x) for x in info["rank_episodes"]]
            self.ledgers: list[dict[str, Any] | None] = list(info.get("rank_ledgers") or [None] * self.world)
        else:  # a new run, or another group size: the remaining episodes are dealt anew
            self.base, self.rank_episodes, self.ledgers = c["episodes"], [0] * self.world, [None] * self.world
            if info is not None and self.rank == 0:
                print(
                    f"the group has {self.world} ranks, the checkpoint {info['world_size']}: episodes dealt anew",
                    file=sys.stderr,
                )
        self.ledger = RankLedger(
            self.rank, self.world, base=self.base, completed=self.rank_episodes[self.rank], updates=c["updates"],
            state=self.ledgers[self.rank], n_slots=ledger_slots(self.cfg.envs, self.cfg.rollout),
        )  # fmt: skip
        return {**c, "episodes": self.base + sum(self.rank_episodes)}

    def make_counters(self, start: dict[str, Any]) -> Counters:
        """The whole group's counters (episodes, agent-steps, updates), the same on every rank."""
        self.counters = Counters(start={k: start[k] for k in ("episodes", "agent_steps", "updates")})
        return self.counters

    def _make_envs(self) -> list[Any]:
        settings = self.settings
        if self.problem.name == "furnlift":  # this rank's shard of the training scenes
            shard = scene_shard(resolve_scenes(settings.task.scenes), self.rank, self.world)
            settings = settings.replace(task=settings.task.replace(scenes=",".join(shard)))
        problem = Problem(self.problem.name, settings)
        size = getattr(self.model, "input_size", None)
        n = self.cfg.envs
        return [problem.make_env("train", self.rank * n + i, size=size) for i in range(n)]

    # ---- the updates ---------------------------------------------------------------------------------------------
    def _idle_update(self) -> None:
        """A rank without episodes left takes part in the updates with no gradient, and steps as the others do (as
        many times as a rollout steps: ``--algo ppo`` takes several)."""
        opt = self.optimizer
        for _ in range(steps_per_rollout(self.cfg, self.cfg.envs)):
            opt.zero_grad(set_to_none=True)
            if self.sync.reduce(self.params, False):
                if self.cfg.grad_clip > 0:
                    clip_grad_inf_norm_(self.params, self.cfg.grad_clip)
                opt.step()
                self.ledger.add_update()

    def run(self) -> None:
        report, counters = self.report, self.counters
        seed = int(self.settings.run.seed)
        torch.manual_seed(seed * 1000 + self.rank)  # rank-own streams (episodes are seeded by their index)
        learner = self.batched.make_learner(
            self._make_envs(), self.ledger, record=self.record, applier=self.sync, stream=self.rank
        )
        if self.on_update is not None:
            self.on_update(0, self.model, None)
        try:
            with stop_flag() as flag:
                self.sync.flag = flag
                while True:
                    t0 = time.perf_counter()
                    self.sync.working = True
                    more, ended = learner.rollout(count=False)
                    if not more:
                        self.sync.working = False
                        self._idle_update()
                    totals = self.sync.last
                    self.rollout_s += time.perf_counter() - t0 - totals.seconds
                    self.sync_s += totals.seconds
                    # the ledger before this update's episodes are counted: they are still pending in it, and are
                    # taken off one by one below as the loop counts them, so that a checkpoint written between two
                    # of them holds exactly the episodes logged (the others run again after a resume)
                    before = self.ledger.state()
                    logs: list[EpisodeLog] = []
                    for e in ended:  # counted in this rank's ledger after the update that holds their last steps
                        learner.complete(e, logs.append)
                    parts: list[Any] = [None] * self.world
                    dist.all_gather_object(parts, ([asdict(x) for x in logs], before), group=self.group.cpu)
                    if totals.gradients > 0:
                        counters.add_update()
                        self.updates_since += 1
                        if self.on_update is not None:
                            self.on_update(counters.updates, self.model, learner.last if more else None)
                    for r, (rows, ledger) in enumerate(parts):
                        self.ledgers[r] = ledger
                        for row in rows:
                            log = EpisodeLog(**row)
                            ledger["pending_episodes"].remove(log.episode)
                            ledger["completed"] += 1
                            self.rank_episodes[r] = ledger["completed"]
                            counters.complete(log.agent_steps)
                            report.episode(log)
                            report.validate()
                    if totals.stop:
                        raise Interrupted(f"stopped by a signal at episode {report.done}; checkpoint written")
                    if totals.working == 0:
                        break
        finally:
            learner.close()

    # ---- the loop's hooks ----------------------------------------------------------------------------------------
    def checkpoint_state(self) -> tuple[dict[str, Any], dict[str, Any] | None]:
        ranks = {
            "world_size": self.world, "base": self.base, "rank_episodes": list(self.rank_episodes),
            "rank_ledgers": list(self.ledgers),
        }  # fmt: skip
        return self.counters.snapshot(), {"distributed": ranks}

    def perf(self) -> dict[str, float]:
        n = max(self.updates_since, 1)
        out = {
            "perf/ranks": float(self.world),
            "perf/updates": float(self.counters.updates),
            "perf/rollout_ms": 1000.0 * self.rollout_s / n,  # rank 0's rollouts per update
            "perf/sync_ms": 1000.0 * self.sync_s / n,  # the all-reduce, waiting for the slowest rank included
        }
        self.updates_since, self.sync_s, self.rollout_s = 0, 0.0, 0.0
        return out

    def finish(self, checkpoint: Any, *, interrupted: bool) -> None:
        self.group.barrier()  # nobody leaves before rank 0's checkpoint is on disk
        if interrupted and self.rank == 0:
            self.report.alert(
                f"stopped by a signal at episode {self.report.done}: checkpoint {checkpoint} written (--resume)"
            )
