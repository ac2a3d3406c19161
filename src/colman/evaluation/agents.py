"""Agents ``colman eval`` can score, behind one small interface a trained policy can implement too.

An agent is told when an episode starts (``reset``) and maps the observations of a joint step to one action per
agent (``act``). ``needs_frames = False`` lets the evaluator skip reading frames for agents that never look.
Agents are built by name from :data:`AGENTS` (``"module:attribute"`` of a factory ``f(configs) -> Agent``), so an
evaluation worker process can build its own copy; :func:`register_agent` adds one (e.g. a checkpoint policy).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from colman.errors import ConfigError, NotBuiltError
from colman.scenes import scene_number


@runtime_checkable
class Agent(Protocol):
    needs_frames: bool

    def reset(self, env: Any, episode: Any) -> None:
        """A new episode starts (``env``: the FurnLiftEnv, ``episode``: its EpisodeSpec)."""
        ...

    def act(self, observations: Mapping[str, Any], infos: Mapping[str, Any]) -> dict[str, int]:
        """One action index per agent for this joint step."""
        ...


class ExpertAgent:
    """The shortest-path expert of :mod:`colman.tasks.expert` (an upper reference for every metric)."""

    needs_frames = False

    def __init__(self, configs: Mapping[str, Any] | None = None) -> None:
        self.env: Any = None

    def reset(self, env: Any, episode: Any) -> None:
        self.env = env

    def act(self, observations: Mapping[str, Any], infos: Mapping[str, Any]) -> dict[str, int]:
        acts = self.env.expert_actions()
        if acts is None:  # no reachable goal pair left: wait
            p = self.env.action_names.index("Pass")
            return {a: p for a in self.env.possible_agents}
        return acts


class RandomAgent:
    """Uniform random actions, seeded per episode (same numbers however the episodes are split over workers)."""

    needs_frames = False

    def __init__(self, configs: Mapping[str, Any] | None = None) -> None:
        run = (configs or {}).get("run")
        self.seed = int(getattr(run, "seed", 1))
        self.rng = np.random.default_rng(self.seed)
        self.n = 5
        self.agents: list[str] = []

    def reset(self, env: Any, episode: Any) -> None:
        self.rng = np.random.default_rng([self.seed, scene_number(episode.scene), max(episode.index, 0)])
        self.n = len(env.action_names)
        self.agents = list(env.possible_agents)

    def act(self, observations: Mapping[str, Any], infos: Mapping[str, Any]) -> dict[str, int]:
        return {a: int(self.rng.integers(self.n)) for a in self.agents}


#: name -> "module:factory"; the factory takes the run's configs {section: config}.
AGENTS: dict[str, str] = {
    "expert": "colman.evaluation.agents:ExpertAgent",
    "random": "colman.evaluation.agents:RandomAgent",
    "checkpoint": "colman.evaluation.checkpoint_agent:CheckpointAgent",  # needs --checkpoint PATH
}


def register_agent(name: str, target: str) -> None:
    """Make ``--agent NAME`` build ``target`` ("package.module:factory", called with the configs)."""
    AGENTS[name] = target


def make_agent(name: str, configs: Mapping[str, Any], target: str | None = None) -> Agent:
    """Build agent ``name``: a registered name, or ``package.module:factory`` (``--agent my_pkg.agents:make``)."""
    target = target or AGENTS.get(name) or (name if ":" in name else None)
    if target is None:
        raise NotBuiltError(f"no evaluation agent named {name!r}; known: {', '.join(AGENTS)}, or module:factory")
    return _check_agent(_factory(target)(configs), target)


def _factory(target: str) -> Any:
    module, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module)
    except ImportError as e:
        raise ConfigError(
            f"--agent {target}: cannot import {module} ({type(e).__name__}: {e}); install it or put its folder on "
            "PYTHONPATH"
        ) from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"--agent {target}: {module} has no {attr!r}; give module:factory of a callable")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ConfigError(f"--agent {target}: {attr} is not callable; give a factory(configs) that returns an agent")
    return obj


def _check_agent(agent: Any, target: str) -> Agent:
    missing = [m for m in ("reset", "act") if not callable(getattr(agent, m, None))]
    if missing:
        raise ConfigError(
            f"--agent {target} returned a {type(agent).__name__} without {' and '.join(missing)}(); an agent needs "
            "reset(env, episode) and act(observations, infos) -> {agent: action index}"
        )
    if not hasattr(agent, "needs_frames"):
        try:
            agent.needs_frames = True  # it may look at the frames: render them
        except AttributeError:
            pass
    return agent
