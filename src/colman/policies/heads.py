"""Decentralised policy heads on the TBONE belief: marginal and SYNC (mixture of marginals). Critic per agent.

Both share their layers across agents (the agents are the batch; the agent embedding tells them apart), as
Cordial Sync does, and both return (log_alpha [B, m], log_pi [B, A, m, n], values [B, A]):

- marginal: actor Linear(512 -> n); m = 1 and log_alpha = 0, so the joint policy is pi^1 (x) pi^2.
- SYNC: actor Linear(512 -> m*n) gives m component policies per agent; mixture weights
  alpha = softmax(MLP(A*8 -> 64 -> 64 -> m)) on the agents' reply messages in agent order. Each agent can compute
  alpha locally (its own reply and the one it heard), so alpha is one [B, m] tensor shared by the agents.
  Without communication alpha must not depend on the other agent, so the MLP reads zeros: alpha becomes a learnt
  constant and the shared seed still synchronises j (colman's choice; Cordial Sync has no no-comm SYNC model).

Actor and critic keep the fan-uniform initialisation (Cordial Sync's ``weights_init`` runs after its actor's
``norm_col_init`` and overwrites it; see colman.policies.init).

The central head (one 25-way joint policy) is a different model: see colman.policies.central.
"""

from __future__ import annotations

import torch
from torch import nn

from colman.policies.tbone import HIDDEN, SYMBOL_DIM, CoreOutput


class MarginalHead(nn.Module):
    def __init__(self, n_actions: int = 5, hidden: int = HIDDEN) -> None:
        super().__init__()
        self.n_actions = n_actions
        self.actor = nn.Linear(hidden, n_actions)
        self.critic = nn.Linear(hidden, 1)

    def forward(self, core: CoreOutput) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b, a, _ = core.belief.shape
        log_pi = torch.log_softmax(self.actor(core.belief), dim=-1).unsqueeze(2)
        log_alpha = core.belief.new_zeros(b, 1)
        return log_alpha, log_pi, self.critic(core.belief).squeeze(-1)


class SyncHead(nn.Module):
    def __init__(
        self, n_agents: int = 2, n_actions: int = 5, mixture: int = 2, comm: bool = True, hidden: int = HIDDEN
    ) -> None:
        super().__init__()
        self.n_actions = n_actions
        self.mixture = mixture
        self.comm = comm
        self.actor = nn.Linear(hidden, mixture * n_actions)
        self.critic = nn.Linear(hidden, 1)
        d = n_agents * SYMBOL_DIM
        self.alpha = nn.Sequential(nn.Linear(d, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, mixture))

    def forward(self, core: CoreOutput) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b, a, _ = core.belief.shape
        replies = core.reply_messages.reshape(b, -1)
        if not self.comm:
            replies = torch.zeros_like(replies)
        log_alpha = torch.log_softmax(self.alpha(replies), dim=-1)
        logits = self.actor(core.belief).view(b, a, self.mixture, self.n_actions)
        return log_alpha, torch.log_softmax(logits, dim=-1), self.critic(core.belief).squeeze(-1)
