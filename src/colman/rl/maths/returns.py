"""Discounted returns and generalised advantage estimates (GAE) of one rollout.

Pure functions on tensors shaped ``[T, ...]`` (time first; any trailing shape, e.g. ``[T, A]`` for A agents).
``dones[t]`` is 1 when the episode ended on step t: nothing after step t flows back into step t.
``bootstrap`` is the critic's value of the state after the last step (ignored where the last step ended an
episode). In colman a rollout never crosses an episode boundary (as in Cordial Sync: a rollout stops at the
end of an episode), but the done mask keeps these functions correct for any rollout.
"""

from __future__ import annotations

import torch
from torch import Tensor


def _done_mask(rewards: Tensor, dones: Tensor | None) -> Tensor:
    if dones is None:
        return torch.zeros_like(rewards)
    d = dones.to(rewards.dtype)
    while d.dim() < rewards.dim():  # a done flag per step applies to every agent
        d = d.unsqueeze(-1)
    return d.expand_as(rewards)


def discounted_returns(rewards: Tensor, bootstrap: Tensor, gamma: float, dones: Tensor | None = None) -> Tensor:
    """R_t = r_t + gamma * (1 - done_t) * R_{t+1}, with R_T = bootstrap.

    rewards: [T, ...]; bootstrap: [...] (the value after the last step); dones: [T] or [T, ...].
    """
    d = _done_mask(rewards, dones)
    out = torch.empty_like(rewards)
    running = bootstrap.to(rewards.dtype).expand_as(rewards[0]).clone()
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * (1.0 - d[t]) * running
        out[t] = running
    return out


def gae_advantages(
    rewards: Tensor, values: Tensor, bootstrap: Tensor, gamma: float, lam: float, dones: Tensor | None = None
) -> Tensor:
    """GAE: A_t = sum_k (gamma lam)^k delta_{t+k}, delta_t = r_t + gamma (1 - done_t) V_{t+1} - V_t.

    With lam = 1 (Cordial Sync's tau) this equals the n-step return minus the value, R_t - V_t.
    values: [T, ...] (detached or not; the result carries their graph); bootstrap: [...] = V_T.
    """
    d = _done_mask(rewards, dones)
    nxt = torch.cat([values[1:], bootstrap.to(values.dtype).expand_as(values[0]).unsqueeze(0)], dim=0)
    deltas = rewards + gamma * (1.0 - d) * nxt - values
    out = torch.empty_like(deltas)
    running = torch.zeros_like(deltas[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * lam * (1.0 - d[t]) * running
        out[t] = running
    return out
