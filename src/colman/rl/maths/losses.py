"""A3C actor-critic loss and the imitation cross-entropy: pure functions on tensors (the SYNC log-probabilities
they take come from colman.policies.distributions).

Conventions (as Cordial Sync's ``A3CAgent.a3c_loss`` in ``rl_base/agent.py`` and ``MultiAgent.loss`` in ``rl_multi_agent/agents.py``):

- per agent: policy = -sum_t log pi(a_t) * A_t (A_t is GAE, detached), value = value_coef * sum_t 0.5 * (R_t - V_t)^2
  (with value_coef 0.5 that is 0.25 * adv^2 per step), entropy = -entropy_coef * sum_t H_t;
- summed over agents, then divided by the number of steps T of the rollout (losses averaged over steps);
- imitation: -mean_t log P_joint(expert pair at t) over the steps that have an expert pair.

Shapes: time first, ``[T, A]`` for per-agent quantities (A agents), ``[A]`` for the bootstrap value.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from colman.rl.maths.returns import discounted_returns, gae_advantages


@dataclass
class A3CLoss:
    """The three A3C terms (already averaged over steps) and their sum."""

    policy: Tensor
    value: Tensor
    entropy: Tensor

    @property
    def total(self) -> Tensor:
        return self.policy + self.value + self.entropy


@dataclass
class A3CStepTerms:
    """The per-step, per-agent pieces of the A3C loss, ``[T, ...]``, before coefficients and sums.

    ``policy_gain`` = log pi(a_t) * A_t (GAE, detached), ``half_sq_error`` = 0.5 * (R_t - V_t)^2 (with the critic's
    graph), ``entropy`` = H_t. :func:`a3c_loss` sums them over a rollout; the batched learner weights them per step.
    """

    policy_gain: Tensor
    half_sq_error: Tensor
    entropy: Tensor


def a3c_step_terms(
    log_probs: Tensor,
    entropies: Tensor,
    values: Tensor,
    rewards: Tensor,
    bootstrap: Tensor,
    *,
    gamma: float = 0.99,
    gae_lambda: float = 1.0,
    dones: Tensor | None = None,
) -> A3CStepTerms:
    """The per-step terms of :func:`a3c_loss` (same shapes as ``rewards``; ``bootstrap`` is rewards[0]'s shape)."""
    boot = bootstrap.detach()
    returns = discounted_returns(rewards, boot, gamma, dones)
    advantage = returns - values  # the critic's error, with gradient into the critic
    gae = gae_advantages(rewards, values.detach(), boot, gamma, gae_lambda, dones)
    return A3CStepTerms(policy_gain=log_probs * gae, half_sq_error=0.5 * advantage.pow(2), entropy=entropies)


def a3c_loss(
    log_probs: Tensor,
    entropies: Tensor,
    values: Tensor,
    rewards: Tensor,
    bootstrap: Tensor,
    *,
    gamma: float = 0.99,
    gae_lambda: float = 1.0,
    entropy_coef: float = 0.01,
    value_coef: float = 0.5,
    dones: Tensor | None = None,
) -> A3CLoss:
    """A3C loss of one rollout for A agents.

    log_probs [T, A]: log-probability each agent's policy gave its action (SYNC: log alpha_j + log pi_j^i(a_i)).
    entropies [T, A]: entropy of each agent's (marginal) policy. values [T, A]: the critic, with its graph.
    rewards [T, A]: per-agent rewards. bootstrap [A]: V after the last step (0 where the episode ended).
    """
    steps = rewards.shape[0]
    terms = a3c_step_terms(
        log_probs, entropies, values, rewards, bootstrap, gamma=gamma, gae_lambda=gae_lambda, dones=dones
    )
    value = value_coef * terms.half_sq_error.sum() / steps
    policy = -terms.policy_gain.sum() / steps
    entropy = -entropy_coef * terms.entropy.sum() / steps
    return A3CLoss(policy=policy, value=value, entropy=entropy)


def ppo_policy_gain(log_probs: Tensor, old_log_probs: Tensor, advantages: Tensor, clip: float) -> Tensor:
    """PPO's clipped surrogate per step (Schulman et al. 2017, eq. 7), the counterpart of ``policy_gain``:
    min(rho * A, clamp(rho, 1 - clip, 1 + clip) * A), rho = exp(log_probs - old_log_probs).

    ``old_log_probs`` and ``advantages`` are the collection's (detached here). At rho = 1 (the first step on a
    rollout) its gradient is A * grad log pi, the A3C policy term's."""
    ratio = torch.exp(log_probs - old_log_probs.detach())
    adv = advantages.detach()
    return torch.minimum(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv)


def expert_log_probs(joint_log_probs: Tensor, expert_actions: Tensor) -> Tensor:
    """log P_joint(expert pair at t) per step: joint_log_probs [T, n, n], expert_actions [T, 2] (long) -> [T]."""
    t = torch.arange(joint_log_probs.shape[0], device=joint_log_probs.device)
    return joint_log_probs[t, expert_actions[:, 0], expert_actions[:, 1]]


def imitation_loss(joint_log_probs: Tensor, expert_actions: Tensor, mask: Tensor | None = None) -> Tensor:
    """Cross-entropy -mean_t log P_joint(expert pair at t).

    joint_log_probs [T, n, n]; expert_actions [T, 2] (long); mask [T] (bool): steps that have an expert pair
    (default all). Returns 0 (a tensor, no graph) when no step has one.
    """
    picked = expert_log_probs(joint_log_probs, expert_actions)
    if mask is not None:
        picked = picked[mask]
    if picked.numel() == 0:
        return joint_log_probs.new_zeros(())
    return -picked.mean()
