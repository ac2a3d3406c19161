"""What the trainer needs from an environment and from a policy model, as two small protocols.

The hogwild worker (:mod:`~colman.rl.strategies.hogwild.worker`) talks only to these, so the trainer runs
unchanged on the FurnLift task (:mod:`~colman.rl.problems.furnlift_adapter`, over colman's models and ParallelEnv)
and on the toy task used to test the machinery (:mod:`~colman.rl.problems.toy`). :class:`OutputPolicy` is the adapter of every model whose forward returns a
:class:`~colman.policies.distributions.PolicyOutput` (colman's policies and the toy SYNC model): the sampling,
log-probabilities and entropies are those of :mod:`colman.policies.distributions`, written once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeAlias

import numpy as np
import torch
from torch import Tensor, nn

from colman.policies.distributions import PolicyOutput, entropy, joint_entropy, joint_log_probs, log_prob, sample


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
    """A recurrent joint policy for one environment (batch 1) with the quantities the losses use."""

    model: nn.Module

    def initial_state(self) -> Any: ...

    def detach_state(self, state: Any) -> Any:
        """The state with its graph cut (truncated BPTT at rollout boundaries)."""
        ...

    def forward(self, frames: Observation, state: Any) -> tuple[Any, Any]:
        """frames [A, H, W, 3] uint8 (or a GoalObservation) -> (output, new state)."""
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


class OutputPolicy:
    """:class:`PolicyAdapter` (batch 1) over a model whose forward returns a
    :class:`~colman.policies.distributions.PolicyOutput`; the central head has one critic trained on the summed
    reward and the joint log-probability / entropy (K = 1), as in Cordial Sync."""

    def __init__(self, model: nn.Module) -> None:
        self.model = model
        self.central = getattr(model, "kind", "") == "central"

    def initial_state(self) -> Any:
        return self.model.initial_state(1)

    def detach_state(self, state: Any) -> Any:
        return tuple(s.detach() for s in state)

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

    def log_prob(self, out: Any, actions: Sequence[int], component: int | None) -> Tensor:
        comp = None if component is None else torch.tensor([component])
        lp = log_prob(out, torch.tensor([list(actions)]), comp)[0]
        return lp[:1] if self.central else lp

    def entropy(self, out: Any) -> Tensor:
        return joint_entropy(out) if self.central else entropy(out)[0]

    def values(self, out: Any) -> Tensor:
        return out.values[0, :1] if self.central else out.values[0]

    def agent_rewards(self, rewards: Sequence[float]) -> Tensor:
        r = torch.as_tensor(list(rewards), dtype=torch.float32)
        return r.sum().unsqueeze(0) if self.central else r

    def joint_log_probs(self, out: Any) -> Tensor:
        return joint_log_probs(out)[0]

    def rollout_terms(
        self, outs: Sequence[Any], actions: Sequence[Sequence[int]], components: Sequence[int | None], joint: bool
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """log_prob, entropy, values ``[T, K]`` and joint log-probs ``[T, n, n]`` of T batch-1 steps at once.

        The same numbers as the per-step methods, from the T outputs concatenated along the batch.
        """

        def cat(name: str) -> Tensor | None:
            first = getattr(outs[0], name)
            return None if first is None else torch.cat([getattr(o, name) for o in outs])

        out = PolicyOutput(
            outs[0].kind,
            torch.cat([o.values for o in outs]),
            (),
            log_alpha=cat("log_alpha"),
            log_pi=cat("log_pi"),
            log_joint=cat("log_joint"),
            shared_critic=outs[0].shared_critic,
        )
        comp = None if components[0] is None else torch.tensor(list(components))
        lp = log_prob(out, torch.tensor([list(a) for a in actions]), comp)
        if self.central:
            lp, ent, val = lp[:, :1], joint_entropy(out)[:, None], out.values[:, :1]
        else:
            ent, val = entropy(out), out.values
        return lp, ent, val, (joint_log_probs(out) if joint else None)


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
