"""DAgger warm start: when to take the expert's action, and when each loss applies.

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
