"""DAgger warm start: when to take the expert's action, and how the rollout's losses combine.

As in Cordial Sync's code (``rl_multi_agent/agents.py``: ``take_expert_action_prob = 0.9 * (1 - ep / 10000)``):

- for episode e <= warm_episodes, each joint step takes the expert's joint action with probability
  expert_prob * (1 - e / warm_episodes) (a per-step coin flip, training only), afterwards never;
- the imitation loss -log P_joint(expert pair) is applied on every step of the whole run (``imitation_whole_run``;
  off: only while the expert probability is above 0);
- the A3C loss is applied only to rollouts in which no expert action was executed (the expert's actions are not
  the policy's samples, so the policy gradient would be off-policy); ``a3c_on_expert_rollouts`` lifts that.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from torch import Tensor

from colman.config.train import DaggerConfig


def expert_probability(episode: int, cfg: DaggerConfig) -> float:
    """Probability that a joint step of training episode ``episode`` (0-based count) takes the expert's action."""
    if cfg.warm_episodes <= 0 or episode > cfg.warm_episodes:
        return 0.0
    return cfg.expert_prob * (1.0 - episode / cfg.warm_episodes)


def take_expert(p: float, rng: random.Random) -> bool:
    """One coin flip: True with probability ``p`` (never draws when p is 0, so RNG streams stay put)."""
    return p > 0.0 and rng.random() < p


def imitation_active(episode: int, cfg: DaggerConfig) -> bool:
    """Whether the imitation loss applies in this episode."""
    if cfg.imitation_coef <= 0.0:
        return False
    return cfg.imitation_whole_run or expert_probability(episode, cfg) > 0.0


@dataclass
class RolloutLoss:
    """The loss of one rollout and the parts that went into it (floats are for logging)."""

    total: Tensor | None
    parts: dict[str, float]
    a3c_applied: bool


def combine(
    a3c: Tensor | None,
    a3c_parts: dict[str, Tensor] | None,
    imitation: Tensor | None,
    took_expert: bool,
    cfg: DaggerConfig,
) -> RolloutLoss:
    """The rollout's loss: imitation_coef * imitation (when given) + A3C (only if no expert step, unless allowed)."""
    total: Tensor | None = None
    parts: dict[str, float] = {}
    use_a3c = a3c is not None and (not took_expert or cfg.a3c_on_expert_rollouts)
    if use_a3c:
        assert a3c is not None
        total = a3c
        for k, v in (a3c_parts or {}).items():
            parts[k] = float(v.detach())
    if imitation is not None and cfg.imitation_coef > 0.0:
        term = cfg.imitation_coef * imitation
        parts["imitation"] = float(imitation.detach())
        total = term if total is None else total + term
    if total is not None:
        parts["total"] = float(total.detach())
    return RolloutLoss(total=total, parts=parts, a3c_applied=use_a3c)
