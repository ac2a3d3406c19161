"""The central baseline: one policy sees both agents' frames and picks the joint action (25-way).

As in Cordial Sync's central FurnLift model (read in its code): a per-agent encoder (the CNN with narrower final
channels, 19 by default, shared by the two frames) -> concatenated -> Linear(-> 1024) ReLU -> LSTM(1024 -> 512) ->
belief = h + MLP(h) (512 -> 512 -> 512, each Linear followed by ReLU) -> joint logits Linear(512 -> 25) plus the
outer product of the two agents' marginal logit vectors (Linear(512 -> 2*5)): logit[a, b] += m1[a] * m2[b], the
product of the logits themselves, as the reference code computes it. One critic; train it on the summed reward. No agent embedding and no TBONE communication (there is
only one "agent"); ``comm`` is ignored.

As in the reference, the recurrent state carried to the next step is (belief, c): the post-MLP belief replaces the
LSTM's h. Initialisation (colman.policies.init): every Linear fan-uniform (joint actor and critic included), the
marginal actors norm-column 0.01, the LSTM PyTorch's default.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from colman.encoders.base import Encoder
from colman.policies.distributions import PolicyOutput
from colman.policies.init import init_norm_col_, init_policy_
from colman.policies.model import PolicyModel, State
from colman.policies.tbone import HIDDEN

FUSED = 1024
CENTRAL_CNN_CHANNELS = 19


class CentralPolicy(PolicyModel):
    kind = "central"

    def __init__(self, encoder: Encoder, n_agents: int = 2, n_actions: int = 5, goal: nn.Module | None = None) -> None:
        if n_agents != 2:
            raise ValueError("the central head is defined for 2 agents")
        super().__init__(encoder, n_agents, n_actions, goal)
        self.fuse = nn.Linear(self.feature_dim * n_agents, FUSED)
        self.lstm = nn.LSTMCell(FUSED, HIDDEN)
        self.mlp = nn.Sequential(nn.Linear(HIDDEN, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU())
        self.joint_actor = nn.Linear(HIDDEN, n_actions * n_actions)
        self.marginal_actor = nn.Linear(HIDDEN, n_agents * n_actions)
        self.critic = nn.Linear(HIDDEN, 1)
        init_policy_(self)

    def reset_head_parameters(self) -> None:
        init_norm_col_(self.marginal_actor)  # Cordial Sync: norm_col_init(0.01) per marginal actor, after weights_init

    def initial_state(self, batch: int = 1) -> State:
        z = torch.zeros(batch, HIDDEN, device=self.fuse.weight.device)
        return z, z.clone()

    def forward(self, frames: Any, state: State | None = None, goal: Any = None) -> PolicyOutput:
        feats = self.encode(frames, goal)
        b = feats.shape[0]
        if state is None:
            state = self.initial_state(b)
        x = torch.relu(self.fuse(feats.reshape(b, -1)))
        h, c = self.lstm(x, (state[0], state[1]))
        x = h + self.mlp(h)
        n = self.n_actions
        marg = self.marginal_actor(x).view(b, 2, n)
        logits = self.joint_actor(x).view(b, n, n) + marg[:, 0, :, None] * marg[:, 1, None, :]
        log_joint = torch.log_softmax(logits.view(b, -1), dim=-1).view(b, n, n)
        values = self.critic(x).expand(b, self.n_agents)
        return PolicyOutput("central", values, (x, c), log_joint=log_joint, shared_critic=True, extras={"belief": x})
