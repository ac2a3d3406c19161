"""What the trainer needs from an environment and from a policy model, as two small protocols.

The worker (:mod:`colman.rl.worker`) talks only to these, so the trainer runs unchanged on the FurnLift task
(:mod:`colman.rl.furnlift`, over colman's models and ParallelEnv) and on the toy task used to test the machinery
(:mod:`colman.rl.toy`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor, nn


class TrainEnv(Protocol):
    """One training environment for A agents acting jointly."""

    n_agents: int
    n_actions: int

    def reset(self, seed: int) -> np.ndarray:
        """Start an episode (deterministic in ``seed``); returns the frames [A, H, W, 3] uint8."""
        ...

    def reset_eval(self, key: Any) -> np.ndarray:
        """Start fixed evaluation episode ``key`` (one of ``Problem.eval_keys``); returns the frames."""
        ...

    def step(self, actions: Sequence[int]) -> tuple[np.ndarray, list[float], bool, dict[str, float]]:
        """One joint step -> (frames, per-agent rewards, episode over, episode metrics when over else {})."""
        ...

    def expert_actions(self) -> Sequence[int] | None:
        """The expert's joint action for the current state (None where it has none)."""
        ...

    def close(self) -> None: ...


class PolicyAdapter(Protocol):
    """A recurrent joint policy for one environment (batch 1) with the quantities the losses use."""

    model: nn.Module

    def initial_state(self) -> Any: ...

    def detach_state(self, state: Any) -> Any:
        """The state with its graph cut (truncated BPTT at rollout boundaries)."""
        ...

    def forward(self, frames: np.ndarray, state: Any) -> tuple[Any, Any]:
        """frames [A, H, W, 3] uint8 -> (output, new state)."""
        ...

    def sample(self, out: Any, generator: torch.Generator) -> tuple[list[int], int | None]:
        """Joint action (one per agent) and the SYNC component (None for other heads)."""
        ...

    def greedy(self, out: Any) -> list[int]:
        """Most probable joint action (evaluation)."""
        ...

    def log_prob(self, out: Any, actions: Sequence[int], component: int | None) -> Tensor:
        """[K]: per-agent log-probability as A3C uses it (SYNC: log alpha_j + log pi_j^i(a_i)); central: K = 1."""
        ...

    def entropy(self, out: Any) -> Tensor:
        """[K]: entropy of each agent's marginal policy (central: K = 1, the joint's entropy)."""
        ...

    def values(self, out: Any) -> Tensor:
        """[K]: the critic per agent (K = A), or K = 1 for a central model with one critic."""
        ...

    def agent_rewards(self, rewards: Sequence[float]) -> Tensor:
        """[K]: the rewards the critics learn (per agent; a central critic gets their sum)."""
        ...

    def joint_log_probs(self, out: Any) -> Tensor:
        """[n, n]: log P_joint over the joint actions of two agents (for the imitation loss)."""
        ...


def rollout_terms(
    policy: PolicyAdapter,
    outs: Sequence[Any],
    actions: Sequence[Sequence[int]],
    components: Sequence[int | None],
    joint: bool,
) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
    """A rollout's log-probabilities, entropies, values ``[T, K]`` and (``joint``) joint log-probs ``[T, n, n]``.

    An adapter with a ``rollout_terms`` method computes them over the T steps at once (FurnLift's models: one set
    of small tensor ops and their backward, instead of one per step); others go step by step.
    """
    batched = getattr(policy, "rollout_terms", None)
    if batched is not None:
        return batched(outs, actions, components, joint)
    lp = torch.stack([policy.log_prob(o, a, c) for o, a, c in zip(outs, actions, components, strict=True)])
    ent = torch.stack([policy.entropy(o) for o in outs])
    val = torch.stack([policy.values(o) for o in outs])
    jl = torch.stack([policy.joint_log_probs(o) for o in outs]) if joint else None
    return lp, ent, val, jl


def detach(state: Any) -> Any:
    """Detach every tensor in a (nested tuple / list / dict) recurrent state."""
    if torch.is_tensor(state):
        return state.detach()
    if isinstance(state, tuple):
        return tuple(detach(s) for s in state)
    if isinstance(state, list):
        return [detach(s) for s in state]
    if isinstance(state, dict):
        return {k: detach(v) for k, v in state.items()}
    return state


def copy_weights(dst: nn.Module, src: nn.Module, *, trainable_only: bool = True) -> None:
    """Copy ``src``'s parameters (only the trainable ones by default) and buffers into ``dst`` in place.

    A frozen encoder (CLIP) is copied once when the worker starts, not before every rollout.
    """
    with torch.no_grad():
        for dp, sp in zip(dst.parameters(), src.parameters(), strict=True):
            if sp.requires_grad or not trainable_only:
                dp.copy_(sp)
        for db, sb in zip(dst.buffers(), src.buffers(), strict=True):
            db.copy_(sb)
