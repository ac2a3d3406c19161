"""``--algo ppo``: several clipped optimiser steps per rollout of the batched learner (colman's option; the paper
and its reference code train with A3C, one step per rollout).

The batched learner takes one Adam step per ``--envs`` x ``--rollout`` joint steps, and Adam moves each weight by
about the learning rate per step whatever the batch: per episode it moves the weights less than the hogwild
workers do, one step per environment rollout. PPO (Schulman et al. 2017, "Proximal Policy Optimization
Algorithms") takes more steps on the same experience: ``--ppo-epochs`` passes over the rollout, each of
``--ppo-minibatches`` steps on a share of the environments (whole environments: a recurrent policy is replayed
along its rollout, from the rollout's start state through the same resets).

Per step the loss is the batched A3C loss (:func:`colman.rl.strategies.batched.loss.batch_loss`: the same
per-segment weights, entropy and imitation terms) with two changes: the policy term is the clipped surrogate
(:func:`colman.rl.maths.losses.ppo_policy_gain`) on advantages fixed at collection, and the value term regresses
the returns fixed at collection. At one pass of one step (``--ppo-epochs 1 --ppo-minibatches 1``) the step is
A3C's (the ratio is 1 and the gradients agree). With one minibatch the first step uses the collection's forwards,
with their graph, as A3C does; every other step replays its share of the rollout: a pass costs about one forward
and one backward of the rollout.

The per-episode losses logged are those of the last pass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from colman.rl.strategies.batched.loss import Batch, batch_loss, ppo_targets
from colman.rl.strategies.batched.policy import BatchedPolicy, State


@dataclass
class Replay:
    """What the passes replay of a rollout's T forwards."""

    frames: list[torch.Tensor]  # T: [N, A, H, W, 3] uint8 on the device, what each forward saw
    goals: list[list[str | None] | None]  # T: each environment's target class at that step (or None)
    zeroed: torch.Tensor  # [T, N] bool: the state rows zeroed after step t (an episode ended or started over)


def replay(policy: BatchedPolicy, rep: Replay, start: State, cols: torch.Tensor) -> list[Any]:
    """The forwards of the environments ``cols`` along the rollout, with their graph: from their rows of the
    rollout's start state, zeroing rows where the rollout did."""
    dev = start[0].device
    state: State = tuple(s[cols.to(dev)] for s in start)
    c = cols.tolist()
    outs = []
    for t, frames in enumerate(rep.frames):
        goals = rep.goals[t]
        out, state = policy.forward(
            frames[cols.to(frames.device)], state, None if goals is None else [goals[i] for i in c]
        )
        outs.append(out)
        z = rep.zeroed[t, cols]
        if bool(z.any()):
            state = policy.reset_state(state, z)
    return outs


def steps_per_rollout(cfg: Any, envs: int) -> int:
    """Optimiser steps the batched learner takes per rollout of ``envs`` environments: 1 (A3C) or PPO's passes x
    minibatches."""
    return cfg.ppo_epochs * min(cfg.ppo_minibatches, envs) if cfg.algo == "ppo" else 1


def minibatches(n: int, k: int, generator: torch.Generator) -> list[torch.Tensor]:
    """``n`` environments in ``k`` shares of a random order (sizes differ by at most one), each sorted."""
    order = torch.randperm(n, generator=generator)
    return [part.sort().values for part in order.chunk(k)]


def ppo_update(learner: Any, outs: list[Any], b: Batch, rep: Replay) -> None:
    """``--ppo-epochs`` x ``--ppo-minibatches`` optimiser steps on the rollout ``b`` (``outs``: its collection's
    forwards; with their graph when there is one minibatch) of ``learner`` (the
    :class:`~colman.rl.strategies.batched.learner.BatchedLearner` that collected it: its steps are its ``apply``)."""
    cfg, policy = learner.cfg, learner.policy
    targets = ppo_targets(policy, outs, b, cfg)
    k = steps_per_rollout(cfg, learner.n) // cfg.ppo_epochs
    for epoch in range(cfg.ppo_epochs):
        last = epoch == cfg.ppo_epochs - 1
        for cols in minibatches(learner.n, k, learner.gen):
            part = b.columns(cols)
            # the first step of one minibatch runs on the weights that collected: the collection's graph serves
            fresh = outs if epoch == 0 and k == 1 and outs[0].values.requires_grad else None
            now = fresh or replay(policy, rep, b.start_state, cols)
            total, seg_parts = batch_loss(policy, now, part, cfg, learner.dagger, targets.columns(cols))
            if last:
                learner.log_parts(b, seg_parts)
            learner.apply(total, b)
