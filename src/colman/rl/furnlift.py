"""The trainer's adapters over colman's FurnLift ParallelEnv and policy models (their public APIs only).

- :class:`FurnLiftTrainEnv`: the :class:`~colman.tasks.env.FurnLiftEnv` as a :class:`~colman.rl.adapters.TrainEnv`
  (frames stacked per agent, rewards as a list, the episode record as metrics, the expert's joint action);
  val / test use the fixed episode sets of :mod:`colman.tasks.episode_sets`, so every model sees the same episodes.
- :class:`FurnLiftPolicy`: a model from :func:`colman.policies.registry.build_model` as a
  :class:`~colman.rl.adapters.PolicyAdapter`, through :mod:`colman.policies.distributions`. The central model
  has one critic trained on the summed reward and the joint log-probability / entropy (K = 1), as in Cordial Sync.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from colman.config.model import ModelConfig
from colman.config.settings import TrainSettings
from colman.config.sim import SimConfig
from colman.config.task import TaskConfig


def n_actions(task: TaskConfig) -> int:
    from colman.tasks.rules import action_names

    return len(action_names(task.action_set))


def build_furnlift_model(model: ModelConfig, sim: SimConfig, task: TaskConfig) -> nn.Module:
    from colman.policies.registry import build_model

    return build_model(model, n_agents=sim.agents, n_actions=n_actions(task))


def numeric_metrics(record: Mapping[str, Any]) -> dict[str, float]:
    """The numeric entries of an episode record (None and strings dropped)."""
    return {
        k: float(v)
        for k, v in record.items()
        if isinstance(v, bool | int | float) and not (isinstance(v, float) and math.isnan(v))
    }


class GoalFrames(np.ndarray):
    """Both agents' frames with the episode's target class riding along (``.goal``), so the trainer passes one
    opaque observation from the environment to a goal-conditioned policy as it passes the frames."""

    goal: str | None

    @classmethod
    def of(cls, frames: np.ndarray, goal: str | None) -> GoalFrames:
        out = frames.view(cls)
        out.goal = goal
        return out

    def __array_finalize__(self, obj: Any) -> None:
        self.goal = getattr(obj, "goal", None)


class FurnLiftTrainEnv:
    """One FurnLift environment for the trainer (train: random episodes of the task's scenes; val/test: fixed)."""

    def __init__(self, settings: TrainSettings, split: str = "train", rank: int = 0, size: int | None = None):
        from colman.tasks.env import FurnLiftEnv

        sim, task = settings.sim, settings.task
        if size is not None and size != sim.size:
            sim = sim.replace(size=size)
        if split != "train":
            task = task.replace(scenes=settings.train.val_scenes if split == "val" else "living-test")
        self.env = FurnLiftEnv(sim, task)
        self.agents = list(self.env.possible_agents)
        self.n_agents = len(self.agents)
        self.n_actions = len(self.env.action_names)

    def _frames(self, obs: Mapping[str, Any]) -> np.ndarray:
        return GoalFrames.of(np.stack([obs[a]["rgb"] for a in self.agents]), self.env.task.target)

    def reset(self, seed: int) -> np.ndarray:
        obs, _ = self.env.reset(seed=seed)
        return self._frames(obs)

    def reset_eval(self, key: Any) -> np.ndarray:
        obs, _ = self.env.reset(options={"episode": key})
        return self._frames(obs)

    def step(self, actions: Sequence[int]) -> tuple[np.ndarray, list[float], bool, dict[str, float]]:
        obs, rewards, term, trunc, infos = self.env.step({a: int(x) for a, x in zip(self.agents, actions, strict=True)})
        done = any(term.values()) or any(trunc.values())
        info = numeric_metrics(infos[self.agents[0]].get("episode", {})) if done else {}
        return self._frames(obs), [rewards[a] for a in self.agents], done, info

    def expert_actions(self) -> list[int] | None:
        return self.env.expert_action_indices()

    @property
    def pickup_index(self) -> int:
        """Index of Pickup in the action set (the invalid-probability-mass diagnostic)."""
        return list(self.env.action_names).index("Pickup")

    def eval_keys(self, split: str, n: int | None) -> list[Any]:
        """The first ``n`` fixed episodes of the split, taken round-robin over its scenes (all 200 per scene: None)."""
        from colman.tasks.episode_sets import fixed_episodes

        scenes = self.env.scenes
        per_scene = 200 if n is None else max(1, math.ceil(n / len(scenes)))
        episodes, _ = fixed_episodes(self.env.task, scenes, per_scene)
        by_scene = [[e for e in episodes if e.scene == s] for s in scenes]
        ordered = [e for k in range(per_scene) for col in by_scene if k < len(col) for e in [col[k]]]
        return ordered if n is None else ordered[:n]

    def close(self) -> None:
        self.env.close()


class FurnLiftPolicy:
    """:class:`~colman.rl.adapters.PolicyAdapter` over a colman policy model (batch 1)."""

    def __init__(self, model: nn.Module) -> None:
        self.model = model
        self.central = getattr(model, "kind", "") == "central"

    def initial_state(self) -> Any:
        return self.model.initial_state(1)

    def detach_state(self, state: Any) -> Any:
        return tuple(s.detach() for s in state)

    def forward(self, frames: np.ndarray, state: Any) -> tuple[Any, Any]:
        goal = getattr(frames, "goal", None) if getattr(self.model, "goal_conditioned", False) else None
        if goal is None:
            out = self.model(torch.from_numpy(np.ascontiguousarray(frames))[None], state)
        else:
            out = self.model(torch.from_numpy(np.ascontiguousarray(frames))[None], state, goal=[goal])
        return out, out.state

    def sample(self, out: Any, generator: torch.Generator) -> tuple[list[int], int | None]:
        from colman.policies.distributions import sample

        with torch.no_grad():
            s = sample(out, generator)
        return [int(a) for a in s.actions[0]], int(s.component[0])

    def greedy(self, out: Any) -> list[int]:
        from colman.policies.distributions import sample

        with torch.no_grad():
            return [int(a) for a in sample(out, greedy=True).actions[0]]

    def log_prob(self, out: Any, actions: Sequence[int], component: int | None) -> Tensor:
        from colman.policies.distributions import log_prob

        comp = None if component is None else torch.tensor([component])
        lp = log_prob(out, torch.tensor([list(actions)]), comp)[0]
        return lp[:1] if self.central else lp

    def entropy(self, out: Any) -> Tensor:
        from colman.policies.distributions import entropy, joint_entropy

        return joint_entropy(out) if self.central else entropy(out)[0]

    def values(self, out: Any) -> Tensor:
        return out.values[0, :1] if self.central else out.values[0]

    def agent_rewards(self, rewards: Sequence[float]) -> Tensor:
        r = torch.as_tensor(list(rewards), dtype=torch.float32)
        return r.sum().unsqueeze(0) if self.central else r

    def joint_log_probs(self, out: Any) -> Tensor:
        from colman.policies.distributions import joint_log_probs

        return joint_log_probs(out)[0]

    def rollout_terms(
        self, outs: Sequence[Any], actions: Sequence[Sequence[int]], components: Sequence[int | None], joint: bool
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """log_prob, entropy, values ``[T, K]`` and joint log-probs ``[T, n, n]`` of T batch-1 steps at once.

        The same numbers as the per-step methods, from the T outputs concatenated along the batch.
        """
        from colman.policies.distributions import PolicyOutput, entropy, joint_entropy, joint_log_probs, log_prob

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
