"""The batched strategy (``--trainer batched``): N environments in lockstep in this process, one update per rollout.

The learner (:class:`~colman.rl.strategies.batched.learner.BatchedLearner`) turns episodes into updates; this
strategy places the model on ``--device`` and hands each ended episode to the loop once the update that holds its last steps is
applied (:func:`play`; :meth:`BatchedLearner.complete`, with Ctrl-C and SIGTERM held: a checkpoint written on the
interrupt counts exactly the logged episodes). Validation runs inline, in this process.
"""

from __future__ import annotations

from typing import Any

import torch.multiprocessing as mp
from torch import nn

from colman.rl.counters import Counters
from colman.rl.strategies.batched.learner import BatchedLearner, ledger_slots
from colman.rl.strategies.batched.policy import (
    BatchedPolicy,
    amp_note,
    make_optimizer,
    prepare_model,
    resolve_device,
)
from colman.rl.strategies.batched.samplers import make_bank, resolve_samplers
from colman.rl.strategy import Reporter, StrategyBase, unused_options
from colman.threads import available_cpus, use_threads


def learner_threads(threads: int, samplers: int, cpus: int) -> int:
    """``--threads``: 0 (auto) -> the CPUs left after one per sampler process, at least 1."""
    return threads if threads > 0 else max(1, cpus - samplers)


class Batched(StrategyBase):
    name = "batched"
    unused = (("workers", "serial"), "the hogwild workers", "the batched learner: --envs")

    def setup(self, model: nn.Module) -> tuple[nn.Module, Any]:
        self.device = resolve_device(self.cfg.device, note=self.report.note)  # a missing device first: one line
        if self.cfg.algo == "a3c":
            ppo = unused_options(self.cfg, ("ppo_epochs", "ppo_minibatches", "ppo_clip"), "--algo ppo",
                                 "the A3C update: one step per rollout")  # fmt: skip
            if ppo is not None:
                self.report.note(ppo)
        else:
            self.report.note(f"--algo ppo (colman's, not the paper's): {self.cfg.ppo_epochs} passes of "
                           f"{self.cfg.ppo_minibatches} clipped steps ({self.cfg.ppo_clip:g}) over each "
                           f"{self.cfg.rollout}-step rollout; --algo a3c for the reference's update")  # fmt: skip
        # the console script pins every process to one thread (colman.threads); the batched model gains from more
        cpus = available_cpus()
        samplers = resolve_samplers(self.cfg.samplers, self.cfg.envs, cpus)
        threads = use_threads(learner_threads(self.cfg.threads, samplers, cpus))
        self.report.note(f"batched learner on {self.device.type}: {self.cfg.envs} environments, {samplers} sampler "
                       f"processes, torch threads {threads}")  # fmt: skip
        if (amp := amp_note(self.device, self.cfg.amp)) is not None:
            self.report.note(amp)
        model = prepare_model(model, self.device)
        self.workers = self.cfg.envs  # one counter slot per environment
        self.model, self.optimizer = model, make_optimizer(model, self.cfg.lr)
        return self.model, self.optimizer

    def make_counters(self, start: dict[str, Any]) -> Counters:
        self.counters = Counters(n_slots=ledger_slots(self.cfg.envs, self.cfg.rollout), start=start)
        return self.counters

    def make_learner(self, envs: list[Any], counters: Any, **kwargs: Any) -> Any:
        return BatchedLearner(
            envs, BatchedPolicy(self.model, self.device, amp=self.cfg.amp), self.optimizer, counters, self.cfg,
            self.settings.dagger, run_seed=self.settings.run.seed,
            total_episodes=self.cfg.episodes, **kwargs,
        )  # fmt: skip

    def run(self) -> None:
        report = self.report
        size = getattr(self.model, "input_size", None)
        # in this process, or in --samplers sampler processes (rl/strategies/batched/samplers.py)
        envs = make_bank(self.problem, self.cfg.envs, self.cfg.samplers, size, mp.get_context("spawn"),
                         note=report.note)  # fmt: skip
        play(self.make_learner(envs, self.counters), report)


def play(learner: BatchedLearner, report: Reporter) -> None:
    """Rollouts of ``learner`` in this process until no episode is left, each ended episode reported (and a
    validation round requested) once the update that holds its last steps is applied; closes the learner."""
    try:
        while True:
            more, ended = learner.rollout(count=False)
            for e in ended:  # after the update that holds their last steps: a checkpoint here includes it
                learner.complete(e, report.episode)
                report.validate()
            if not more:
                break
    finally:
        learner.close()
