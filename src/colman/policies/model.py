"""The policy models the trainer and evaluator use: frames -> encoder -> core -> head -> PolicyOutput.

Contract (docs/models.md):
- ``forward(frames, state)``: frames uint8 RGB ``[B, A, H, W, 3]`` (or ``[B, A, 3, H, W]``), B environments and
  A agents, ideally ``H = W = model.input_size``; state from ``initial_state(B)`` or the previous output's
  ``.state``. Returns a :class:`~colman.policies.distributions.PolicyOutput`.
- ``initial_state(B)``: a tuple of tensors with the batch first; ``reset_state`` zeroes finished episodes,
  ``detach_state`` cuts the graph at rollout boundaries (truncated BPTT).
- ``parameters()`` / ``state_dict()`` hold only trainable weights; a frozen CLIP is outside both.
"""

from __future__ import annotations

import itertools
from typing import Any

import torch
from torch import nn

from colman.encoders.base import Encoder, as_frames
from colman.policies.distributions import PolicyOutput
from colman.policies.goal import goal_indices
from colman.policies.init import init_policy_
from colman.policies.tbone import TBONECore

State = tuple[torch.Tensor, ...]


def reset_state(state: State, done: torch.Tensor) -> State:
    """Zero the recurrent state of the environments whose episode ended (``done [B]`` bool), keep the others."""
    keep = (~done.bool()).to(state[0].dtype)
    return tuple(s * keep.view(-1, *([1] * (s.dim() - 1))).to(s.device) for s in state)


def detach_state(state: State) -> State:
    """The same state without its autograd history (call it between rollouts)."""
    return tuple(s.detach() for s in state)


class PolicyModel(nn.Module):
    """Common parts: the encoder, the frame handling, and what a checkpoint needs to rebuild the model."""

    kind: str = ""

    def __init__(self, encoder: Encoder, n_agents: int, n_actions: int, goal: nn.Module | None = None) -> None:
        super().__init__()
        self.encoder = encoder
        self.n_agents = n_agents
        self.n_actions = n_actions
        # the target class as input (policies/goal.py); None: the paper's TV-only model, its layers unchanged
        self.goal = goal
        self.build_info: dict[str, Any] = {}  # filled by the registry: config + resolved sizes

    @property
    def feature_dim(self) -> int:
        """Width of each agent's input to the core: the visual features, plus the goal vector if any."""
        return self.encoder.output_dim + (self.goal.output_dim if self.goal is not None else 0)

    @property
    def goal_conditioned(self) -> bool:
        return self.goal is not None

    @property
    def input_size(self) -> int:
        """Square frame side the environment should render (84 for the CNN, the CLIP model's image size)."""
        return self.encoder.input_size

    @property
    def device(self) -> torch.device:
        for t in itertools.chain(self.parameters(), self.buffers()):
            return t.device
        return torch.device("cpu")

    def encode(self, frames: Any, goal: Any = None) -> torch.Tensor:
        """uint8 frames -> features ``[B, A, D]`` (both agents' frames in one encoder call, one cache); a
        goal-conditioned model appends the goal vector of ``goal`` (class names or indices, one per environment)."""
        x = as_frames(frames, self.n_agents)
        b, a = x.shape[:2]
        feats = self.encoder(x.reshape(b * a, *x.shape[2:])).view(b, a, -1)
        if self.goal is None:
            return feats
        if goal is None:
            raise ValueError("this policy is goal-conditioned: pass goal= (the target class of each environment)")
        g = self.goal(goal_indices(goal, b)).to(feats.dtype)
        return torch.cat([feats, g[:, None, :].expand(b, a, g.shape[-1])], dim=-1)

    def cache_stats(self) -> dict[str, float | int] | None:
        """The frozen encoder's cache statistics (hits, misses, hit_rate, ...), None for a trainable encoder."""
        cache = getattr(self.encoder, "cache", None)
        return cache.stats() if cache is not None else None

    def initial_state(self, batch: int = 1) -> State:
        raise NotImplementedError

    def forward(self, frames: Any, state: State | None = None, goal: Any = None) -> PolicyOutput:
        raise NotImplementedError


class TBONEPolicy(PolicyModel):
    """Decentralised agents: encoder -> TBONE (LSTM, talk, reply) -> marginal or SYNC head (critic per agent)."""

    def __init__(self, encoder: Encoder, head: nn.Module, kind: str, n_agents: int = 2, comm: bool = True,
                 goal: nn.Module | None = None) -> None:  # fmt: skip
        super().__init__(encoder, n_agents, head.n_actions, goal)
        self.kind = kind
        self.core = TBONECore(self.feature_dim, n_agents=n_agents, comm=comm)
        self.head = head
        init_policy_(self)

    def initial_state(self, batch: int = 1) -> State:
        return self.core.initial_state(batch, device=self.core.agent_embedding.device)

    def forward(self, frames: Any, state: State | None = None, goal: Any = None) -> PolicyOutput:
        feats = self.encode(frames, goal)
        if state is None:
            state = self.initial_state(feats.shape[0])
        core = self.core(feats, (state[0], state[1]))
        log_alpha, log_pi, values = self.head(core)
        extras = {"belief": core.belief, "talk_probs": core.talk_probs, "reply_probs": core.reply_probs}
        return PolicyOutput(self.kind, values, core.state, log_alpha=log_alpha, log_pi=log_pi, extras=extras)
