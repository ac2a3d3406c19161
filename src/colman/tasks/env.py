"""The FurnLift task as a PettingZoo ``ParallelEnv``, and ``make_env``, the one-line entry point for researchers.

Agents are ``agent_0`` and ``agent_1``; every dict (observations, rewards, terminations, truncations, infos,
actions) is keyed by them. Observation per agent: ``{"rgb": uint8 (size, size, 3)}``, the egocentric frame.
Actions: integers indexing :data:`colman.tasks.rules.ACTION_SETS` (``env.action_names``). An episode ends for both
agents at once: terminated when the TV is lifted, truncated at the agent-step cap. The episode's metric record
(success, MD-SPL, episode length, final distance, reward, counters; see :mod:`colman.tasks.metrics`) is in
``infos[agent]["episode"]`` on the last step.

``reset(options={"episode": spec})`` replays a stored :class:`~colman.tasks.episodes.EpisodeSpec` (fixed
evaluation sets); without it a new episode is drawn in a random scene of the configured set. A scene where no valid
episode can be drawn in 10 tries is left for another random scene with a logged warning, as Cordial Sync's sampler
does; ``FAILED_DRAWS_PER_SCENE`` x (number of scenes) such draws in a row end the run with a DataError (the reference
would retry forever).
``env.expert_actions()`` is the shortest-path expert's joint action for the current state (for DAgger).
"""

from __future__ import annotations

import dataclasses
import logging
import operator
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import logger, spaces
from pettingzoo import ParallelEnv
from PIL import Image

from colman.config import SimConfig, TaskConfig
from colman.errors import ConfigError, DataError
from colman.scenes import resolve_scenes
from colman.sim import make_backend
from colman.tasks.episodes import EpisodeSpec
from colman.tasks.furnlift import SCENE_TRIES, EpisodeDrawError, FurnLiftTask
from colman.tasks.rules import action_names

AGENTS = ("agent_0", "agent_1")
FAILED_DRAWS_PER_SCENE = 2  # reset() gives up after this many failed scene draws in a row per configured scene
_log = logging.getLogger(__name__)


def _resize(frame: np.ndarray, size: int) -> np.ndarray:
    if frame.shape[0] == size and frame.shape[1] == size:
        return frame
    return np.asarray(Image.fromarray(frame).resize((size, size), Image.BILINEAR))


class FurnLiftEnv(ParallelEnv):
    """Two agents find the TV and lift it together (see the module docstring for the API)."""

    metadata = {"name": "colman_furnlift_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(
        self,
        sim: SimConfig | None = None,
        task: TaskConfig | None = None,
        *,
        backend: Any = None,
        seed: int | None = None,
        frames: bool = True,
        render_mode: str | None = None,
    ) -> None:
        """sim / task: configs (defaults if None). backend: a protocol backend (default: ``make_backend(sim)``,
        started on first use). frames=False skips reading frames (blank observations) for agents that never
        look, such as the expert and the random agent. render_mode: None or "rgb_array" (PettingZoo's convention:
        ``render()`` returns frames only when asked for at construction; wrappers such as SuperSuit read it)."""
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode {render_mode!r} is not supported; use None or 'rgb_array'")
        self.sim = sim or SimConfig()
        self.task_cfg = task or TaskConfig()
        self.scenes = resolve_scenes(self.task_cfg.scenes)
        self._backend = backend
        self._task: FurnLiftTask | None = None
        self._frames = frames
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.action_names = action_names(self.task_cfg.action_set)
        size = self.sim.size
        self.observation_spaces = {
            a: spaces.Dict({"rgb": spaces.Box(0, 255, (size, size, 3), dtype=np.uint8)}) for a in AGENTS
        }
        self.action_spaces = {a: spaces.Discrete(len(self.action_names)) for a in AGENTS}
        self._rng = np.random.default_rng(seed)
        self._blank = np.zeros((size, size, 3), dtype=np.uint8)

    # ---- PettingZoo API ---------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    @property
    def task(self) -> FurnLiftTask:
        """The FurnLift task over the backend (created, and the backend started, on first use)."""
        if self._task is None:
            if self._backend is None:
                self._backend = make_backend(self.sim)
            self._task = FurnLiftTask(self._backend, self.sim, self.task_cfg)
        return self._task

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        episode = (options or {}).get("episode")
        if episode is not None:
            spec = episode if isinstance(episode, EpisodeSpec) else EpisodeSpec.from_dict(episode)
            self.task.start(spec)
        else:
            self._sample_random_scene()
        self.agents = list(AGENTS)
        return self._observations(), {a: self._info(i) for i, a in enumerate(AGENTS)}

    def _sample_random_scene(self) -> None:
        """Draw an episode in a random scene; a scene that yields none in SCENE_TRIES tries gives way to another."""
        draws = FAILED_DRAWS_PER_SCENE * len(self.scenes)
        for k in range(draws):
            scene = self.scenes[int(self._rng.integers(len(self.scenes)))]
            try:
                self.task.sample(scene, self._rng, tries=SCENE_TRIES)
                return
            except EpisodeDrawError as e:
                if k == draws - 1:
                    raise DataError(f"{e} ({draws} scene draws in a row had no episode)") from None
                _log.warning("%s; trying a new scene", e)

    def step(self, actions: Mapping[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() after the episode ended; call reset()")
        names = [self._action_name(actions, a) for a in AGENTS]
        out = self.task.step(names)
        obs = self._observations()
        rewards = {a: float(out.rewards[i]) for i, a in enumerate(AGENTS)}
        done = self.task.done
        terminated = {a: bool(out.lifted) for a in AGENTS}
        truncated = {a: bool(done and not out.lifted) for a in AGENTS}
        infos = {a: self._info(i) for i, a in enumerate(AGENTS)}
        if done:
            record = self.task.metrics()
            for a in AGENTS:
                infos[a]["episode"] = record
            self.agents = []
        return obs, rewards, terminated, truncated, infos

    def render(self) -> np.ndarray | None:
        """Both agents' frames side by side, (size, 2 * size, 3) uint8, with ``render_mode="rgb_array"``; None
        (and a warning, as gymnasium does) without a render mode or before the first reset."""
        if self.render_mode is None:
            logger.warn("render() without a render mode returns nothing; create the env with render_mode='rgb_array'")
            return None
        if self._task is None or self._task.spec is None:
            return None
        return np.concatenate([_resize(f, self.sim.size) for f in self.task.frames()], axis=1)

    def state(self) -> np.ndarray:
        return np.concatenate([self._observations()[a]["rgb"] for a in AGENTS], axis=1)

    def close(self) -> None:
        if self._backend is not None and hasattr(self._backend, "stop"):
            self._backend.stop()
        self._backend = None
        self._task = None

    # ---- extras -----------------------------------------------------------------------------------
    def expert_actions(self) -> dict[str, int] | None:
        """The shortest-path expert's action per agent for the current state (None when it has none)."""
        acts = self.task.expert_actions()
        if acts is None:
            return None
        return {a: self.action_names.index(x) for a, x in zip(AGENTS, acts, strict=True)}

    def expert_action_indices(self) -> list[int] | None:
        """The expert's joint action as a list of action indices (agent order), or None."""
        acts = self.expert_actions()
        return None if acts is None else [acts[a] for a in AGENTS]

    @property
    def episode(self) -> EpisodeSpec | None:
        """The spec of the current episode (store it to replay the episode with reset(options={"episode": ...}))."""
        return None if self._task is None else self._task.spec

    def _action_name(self, actions: Mapping[str, Any], agent: str) -> str:
        """The action name of ``actions[agent]``; ValueError for anything but an index in range (a -1 used to
        mean the last action, Pickup, and 2.7 RotateRight, without a word)."""
        if agent not in actions:
            raise ValueError(f"step() needs an action for each of {', '.join(AGENTS)}; {agent} has none")
        n = len(self.action_names)
        try:
            k = operator.index(actions[agent])
        except TypeError:
            k = -1
        if not 0 <= k < n:
            raise ValueError(
                f"action {actions[agent]!r} of {agent} is not an integer in 0..{n - 1} ({self.action_names})"
            )
        return self.action_names[k]

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        if not self._frames:
            return {a: {"rgb": self._blank} for a in AGENTS}
        return {a: {"rgb": _resize(f, self.sim.size)} for a, f in zip(AGENTS, self.task.frames(), strict=True)}

    def _info(self, i: int) -> dict[str, Any]:
        t = self.task
        out = t.last_outcome
        return {
            "scene": t.spec.scene if t.spec else None,
            "target": t.target,  # the class to lift (a goal-conditioned policy reads it)
            "tv_visible": t.visible(i),
            "action_success": None if out is None else bool(out.action_success[i]),
            "agent_steps": t.counters.agent_steps,
        }


def make_env(
    scenes: str | Sequence[str] = "living-train",
    backend: str = "embedded",
    dynamic: bool = True,
    size: int = 84,
    seed: int | None = None,
    *,
    frames: bool = True,
    render_mode: str | None = None,
    **overrides: Any,
) -> FurnLiftEnv:
    """A FurnLift ParallelEnv in one line, e.g. ``make_env(scenes="living-train", backend="embedded", dynamic=True)``.

    scenes: a scene set, comma-separated names, or a list of either (``["FloorPlan201", "living-val"]``); backend: "embedded" or "ai2thor"; dynamic: a TV placed at random
    each episode (False: the scene's own TV); size: frame width/height; seed: seeds episode sampling;
    render_mode: None or "rgb_array" (``env.render()``: both agents' frames side by side).
    overrides: any other SimConfig or TaskConfig field by name (``action_set="paper"``,
    ``visibility_distance=1.5``, ``horizon=30``, ``max_agent_steps=500`` ...). Bad values raise ConfigError.
    """
    sim_fields = {f.name for f in dataclasses.fields(SimConfig)}
    task_fields = {f.name for f in dataclasses.fields(TaskConfig)}
    unknown = sorted(set(overrides) - sim_fields - task_fields)
    if unknown:
        raise ConfigError(
            f"make_env got unknown option(s) {', '.join(unknown)}; use SimConfig or TaskConfig field names"
        )
    sim = SimConfig.from_dict(
        {"backend": backend, "size": size, **{k: v for k, v in overrides.items() if k in sim_fields}}
    )
    if not isinstance(scenes, str):
        scenes = ",".join(map(str, scenes))
    task = TaskConfig.from_dict(
        {
            "scenes": scenes,
            "scene_type": "dynamic" if dynamic else "static",
            **{k: v for k, v in overrides.items() if k in task_fields},
        }
    )
    return FurnLiftEnv(sim, task, seed=seed, frames=frames, render_mode=render_mode)
