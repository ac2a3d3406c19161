"""The trainer's adapters over colman's FurnLift ParallelEnv and policy models (their public APIs only).

- :class:`FurnLiftTrainEnv`: the :class:`~colman.tasks.env.FurnLiftEnv` as a :class:`~colman.rl.adapters.TrainEnv`
  (frames stacked per agent, rewards as a list, the episode record as metrics, the expert's joint action);
  val / test use the fixed episode sets of :mod:`colman.tasks.episode_sets`, so every model sees the same episodes.
  Its observations are :class:`~colman.rl.adapters.GoalObservation`: the frames and the episode's target class.
- :class:`FurnLiftPolicy`: a model from :func:`colman.policies.registry.build_model` as a
  :class:`~colman.rl.adapters.PolicyAdapter` (:class:`~colman.rl.adapters.OutputPolicy`, through
  :mod:`colman.policies.distributions`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from torch import nn

from colman.config.model import ModelConfig
from colman.config.settings import TrainSettings
from colman.config.sim import SimConfig
from colman.config.task import TaskConfig
from colman.policies.registry import build_model
from colman.rl.adapters import GoalObservation, OutputPolicy
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import fixed_episodes
from colman.tasks.rules import action_names


def n_actions(task: TaskConfig) -> int:
    return len(action_names(task.action_set))


def build_furnlift_model(model: ModelConfig, sim: SimConfig, task: TaskConfig) -> nn.Module:
    return build_model(model, n_agents=sim.agents, n_actions=n_actions(task))


def numeric_metrics(record: Mapping[str, Any]) -> dict[str, float]:
    """The numeric entries of an episode record (None and strings dropped)."""
    return {
        k: float(v)
        for k, v in record.items()
        if isinstance(v, bool | int | float) and not (isinstance(v, float) and math.isnan(v))
    }


class FurnLiftTrainEnv:
    """One FurnLift environment for the trainer (train: random episodes of the task's scenes; val/test: fixed)."""

    def __init__(self, settings: TrainSettings, split: str = "train", rank: int = 0, size: int | None = None):
        sim, task = settings.sim, settings.task
        if size is not None and size != sim.size:
            sim = sim.replace(size=size)
        if split != "train":
            task = task.replace(scenes=settings.train.val_scenes if split == "val" else "living-test")
        self.env = FurnLiftEnv(sim, task)
        self.agents = list(self.env.possible_agents)
        self.n_agents = len(self.agents)
        self.n_actions = len(self.env.action_names)

    def _frames(self, obs: Mapping[str, Any]) -> GoalObservation:
        return GoalObservation(np.stack([obs[a]["rgb"] for a in self.agents]), self.env.task.target)

    def reset(self, seed: int) -> GoalObservation:
        obs, _ = self.env.reset(seed=seed)
        return self._frames(obs)

    def reset_eval(self, key: Any) -> GoalObservation:
        obs, _ = self.env.reset(options={"episode": key})
        return self._frames(obs)

    def step(self, actions: Sequence[int]) -> tuple[GoalObservation, list[float], bool, dict[str, float]]:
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
        scenes = self.env.scenes
        per_scene = 200 if n is None else max(1, math.ceil(n / len(scenes)))
        episodes, _ = fixed_episodes(self.env.task, scenes, per_scene)
        by_scene = [[e for e in episodes if e.scene == s] for s in scenes]
        ordered = [e for k in range(per_scene) for col in by_scene if k < len(col) for e in [col[k]]]
        return ordered if n is None else ordered[:n]

    def close(self) -> None:
        self.env.close()


class FurnLiftPolicy(OutputPolicy):
    """:class:`~colman.rl.adapters.PolicyAdapter` over a colman policy model (batch 1): the generic
    :class:`~colman.rl.adapters.OutputPolicy` (a goal-conditioned model gets the target its observation carries)."""
