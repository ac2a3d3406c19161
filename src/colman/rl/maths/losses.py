"""The A3C actor-critic loss's per-step terms and the imitation cross-entropy's log-probabilities: pure functions
on tensors (the SYNC log-probabilities they take come from colman.policies.distributions).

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
class A3CStepTerms:
    """The per-step, per-agent pieces of the A3C loss, ``[T, ...]``, before coefficients and sums.

    ``policy_gain`` = log pi(a_t) * A_t (GAE, detached), ``half_sq_error`` = 0.5 * (R_t - V_t)^2 (with the critic's
    graph), ``entropy`` = H_t. The learner's loss (:func:`colman.rl.strategies.batched.loss.batch_loss`) weighs
    them per step: 1 / T on each step of a rollout of T steps, summed (the conventions above).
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
    """The per-step terms of the A3C loss of a rollout (same shapes as ``rewards``; ``bootstrap`` is rewards[0]'s
    shape): log_probs [T, A] (SYNC: log alpha_j + log pi_j^i(a_i)), entropies [T, A] (each agent's marginal policy),
    values [T, A] (the critic, with its graph), rewards [T, A], bootstrap [A] (V after the last step); ``dones``
    [T]: the steps after which the episode ended (no bootstrap through them)."""
    boot = bootstrap.detach()
    returns = discounted_returns(rewards, boot, gamma, dones)
    advantage = returns - values  # the critic's error, with gradient into the critic
    gae = gae_advantages(rewards, values.detach(), boot, gamma, gae_lambda, dones)
    return A3CStepTerms(policy_gain=log_probs * gae, half_sq_error=0.5 * advantage.pow(2), entropy=entropies)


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
