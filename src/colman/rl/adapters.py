"""What the trainer needs from an environment and from a policy model, as two small protocols.

The learner (:mod:`~colman.rl.strategies.batched.learner`) and validation talk only to these, so the trainer runs
unchanged on the FurnLift task (:mod:`~colman.rl.problems.furnlift_adapter`, over colman's models and ParallelEnv)
and on the toy task used to test the machinery (:mod:`~colman.rl.problems.toy`). :class:`OutputPolicy` is the
batch-1 adapter that plays episodes (validation, ``colman eval``) with every model whose forward returns a
:class:`~colman.policies.distributions.PolicyOutput` (colman's policies and the toy SYNC model); the loss terms of
a rollout are the learner's (:class:`~colman.rl.strategies.batched.policy.BatchedPolicy`), for any number of
environments, one included. The sampling and the distributions are :mod:`colman.policies.distributions`'.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeAlias

import numpy as np
import torch
from torch import Tensor, nn

from colman.policies.distributions import joint_log_probs, sample


@dataclass(frozen=True)
class GoalObservation:
    """Both agents' frames with the episode's target class, so the trainer passes one opaque observation from the
    environment to a goal-conditioned policy as it passes plain frames."""

    frames: np.ndarray  # [A, H, W, 3] uint8
    goal: str | None  # the target class (FurnLift: the episode's), None where the task has none


#: What an environment hands the policy: the frames, or the frames with the episode's target.
Observation: TypeAlias = np.ndarray | GoalObservation


def frames_of(obs: Observation) -> np.ndarray:
    """The frames ``[A, H, W, 3]`` of an observation."""
    return obs.frames if isinstance(obs, GoalObservation) else obs


def goal_of(obs: Observation) -> str | None:
    """The target class an observation carries (None for plain frames)."""
    return obs.goal if isinstance(obs, GoalObservation) else None


class TrainEnv(Protocol):
    """One training environment for A agents acting jointly."""

    n_agents: int
    n_actions: int

    def reset(self, seed: int) -> Observation:
        """Start an episode (deterministic in ``seed``); returns the frames [A, H, W, 3] uint8 (with its target)."""
        ...

    def reset_eval(self, key: Any) -> Observation:
        """Start fixed evaluation episode ``key`` (one of ``Problem.eval_keys``); returns the frames."""
        ...

    def step(self, actions: Sequence[int]) -> tuple[Observation, list[float], bool, dict[str, float]]:
        """One joint step -> (frames, per-agent rewards, episode over, episode metrics when over else {})."""
        ...

    def expert_actions(self) -> Sequence[int] | None:
        """The expert's joint action for the current state (None where it has none)."""
        ...

    def close(self) -> None: ...


class PolicyAdapter(Protocol):
    """A recurrent joint policy playing one environment (batch 1): validation and evaluation."""

    model: nn.Module

    def initial_state(self) -> Any: ...

    def forward(self, frames: Observation, state: Any) -> tuple[Any, Any]:
        """frames [A, H, W, 3] uint8 (or a GoalObservation) -> (output, new state)."""
        ...

    def sample(self, out: Any, generator: torch.Generator) -> tuple[list[int], int | None]:
        """Joint action (one per agent) and the SYNC component (None for other heads)."""
        ...

    def greedy(self, out: Any) -> list[int]:
        """Most probable joint action (evaluation)."""
        ...

    def joint_log_probs(self, out: Any) -> Tensor:
        """[n, n]: log P_joint over the joint actions of two agents (for the imitation loss)."""
        ...


class OutputPolicy:
    """:class:`PolicyAdapter` (batch 1) over a model whose forward returns a
    :class:`~colman.policies.distributions.PolicyOutput`."""

    def __init__(self, model: nn.Module) -> None:
        self.model = model

    def initial_state(self) -> Any:
        return self.model.initial_state(1)

    def forward(self, frames: Observation, state: Any) -> tuple[Any, Any]:
        x = torch.from_numpy(np.ascontiguousarray(frames_of(frames)))[None]
        goal = goal_of(frames) if getattr(self.model, "goal_conditioned", False) else None
        out = self.model(x, state) if goal is None else self.model(x, state, goal=[goal])
        return out, out.state

    def sample(self, out: Any, generator: torch.Generator) -> tuple[list[int], int | None]:
        with torch.no_grad():
            s = sample(out, generator)
        return [int(a) for a in s.actions[0]], int(s.component[0])

    def greedy(self, out: Any) -> list[int]:
        with torch.no_grad():
            return [int(a) for a in sample(out, greedy=True).actions[0]]

    def joint_log_probs(self, out: Any) -> Tensor:
        return joint_log_probs(out)[0]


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
