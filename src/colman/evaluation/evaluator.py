"""Score an agent on a list of episodes, serially or over several processes, each with its own simulator.

:func:`run_episode` plays one episode through the one episode loop of :mod:`colman.rl.episode_loop` (validation
uses it too); :func:`evaluate` maps it over episodes (``workers=1`` runs in this process, the serial mode; more
workers split the list into chunks, one simulator per process, and return the records in the list's order).
``colman eval`` itself (fixed episodes, run directory, tables) is :func:`colman.evaluation.runner.run_evaluation`.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from colman.config import SimConfig, TaskConfig
from colman.evaluation.agents import AGENTS, Agent, make_agent
from colman.processes import die_with_parent
from colman.rl.episode_loop import play_episode
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episodes import EpisodeSpec
from colman.threads import pin_role


class _Scored:
    """An evaluator agent on a FurnLiftEnv, with its observer, as the environment and the actor of the one episode
    loop (:func:`colman.rl.episode_loop.play_episode`): the agent sees the ParallelEnv's observations and infos."""

    def __init__(self, env: FurnLiftEnv, agent: Agent, observer: Any) -> None:
        self.env, self.agent, self.observer = env, agent, observer
        self.spec: EpisodeSpec | None = None
        self.infos: dict[str, Any] = {}

    def reset_eval(self, spec: EpisodeSpec) -> Any:
        obs, self.infos = self.env.reset(options={"episode": spec})
        self.spec = spec
        return obs

    def step(self, actions: dict[str, int]) -> tuple[Any, Any, bool, dict[str, Any]]:
        obs, rewards, term, trunc, self.infos = self.env.step(actions)
        if self.observer is not None:
            self.observer.step(self.env, actions, rewards, self.infos)
        done = any(term.values()) or any(trunc.values())
        if not done:
            return obs, rewards, False, {}
        spec = self.spec
        assert spec is not None
        record = self.infos[self.env.possible_agents[0]]["episode"]
        return obs, rewards, True, {"scene": spec.scene, "scene_type": spec.scene_type, "index": spec.index, **record}

    def begin(self, spec: EpisodeSpec, seed: int) -> None:
        self.agent.reset(self.env, spec)
        if self.observer is not None:
            self.observer.begin(self.env, spec, self.infos)

    def act(self, obs: Any) -> dict[str, int]:
        return self.agent.act(obs, self.infos)

    def metrics(self) -> dict[str, Any]:
        extra = getattr(self.agent, "episode_metrics", None)  # agents with a joint policy: its diagnostics
        return extra() if extra is not None else {}


def run_episode(env: FurnLiftEnv, agent: Agent, spec: EpisodeSpec, observer: Any = None) -> dict[str, Any]:
    """Play one episode to its end (the one episode loop, :func:`colman.rl.episode_loop.play_episode`); returns
    its record (scene, index and every metric).

    An agent with an ``episode_metrics()`` method adds its entries to the record (a checkpoint policy: the
    joint-policy diagnostics). ``observer`` (recordings, :mod:`colman.evaluation.recording`) only reads:
    ``begin(env, spec, infos)``, ``step(env, actions, rewards, infos)`` after each joint step, ``end(env, record)``.
    """
    scored = _Scored(env, agent, observer)
    record = play_episode(scored, scored, spec)
    if observer is not None:
        observer.end(env, record)
    return record


# ---- worker processes -----------------------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _worker_init(sim: dict, task: dict, agent: str, target: str, configs: Mapping[str, Any],
                 observer: Any = None, parent: int = 0) -> None:  # fmt: skip
    if parent:
        die_with_parent(parent)  # a kill -9 of colman eval (or of the study it is a part of) takes the workers too
    pin_role("eval")  # whatever the parent's environment said (see colman.threads)
    agent_obj = make_agent(agent, configs, target)
    _WORKER["agent"] = agent_obj
    _WORKER["observer"] = observer
    _WORKER["env"] = FurnLiftEnv(SimConfig.from_dict(sim), TaskConfig.from_dict(task), frames=agent_obj.needs_frames)


def _worker_run(chunk: list[dict]) -> list[dict[str, Any]]:
    return [run_episode(_WORKER["env"], _WORKER["agent"], EpisodeSpec.from_dict(d), _WORKER["observer"]) for d in chunk]


def evaluate(
    agent_name: str,
    episodes: Sequence[EpisodeSpec],
    sim: SimConfig,
    task: TaskConfig,
    *,
    configs: Mapping[str, Any] | None = None,
    workers: int = 1,
    chunk: int = 10,
    on_episode: Callable[[dict[str, Any]], None] | None = None,
    env: FurnLiftEnv | None = None,
    observer: Any = None,
    agent: Agent | None = None,
) -> list[dict[str, Any]]:
    """Records of ``agent_name`` on ``episodes``, in order. ``on_episode(record)`` after each (progress bars);
    ``observer``: see :func:`run_episode` (each worker process gets its own copy); ``agent``: ``agent_name``
    already built, for the serial mode (worker processes build their own from ``agent_name``)."""
    configs = dict(configs or {})
    pin_role("eval")  # this process; spawned workers inherit the environment and pin themselves again
    if workers <= 1 or len(episodes) <= chunk:
        agent = agent if agent is not None else make_agent(agent_name, configs)
        own = env is None
        env = env or FurnLiftEnv(sim, task, frames=agent.needs_frames)
        try:
            out = []
            for spec in episodes:
                out.append(run_episode(env, agent, spec, observer))
                if on_episode is not None:
                    on_episode(out[-1])
            return out
        finally:
            if own:
                env.close()
    target = AGENTS.get(agent_name, "")
    chunks = [[e.to_dict() for e in episodes[i : i + chunk]] for i in range(0, len(episodes), chunk)]
    results: list[list[dict[str, Any]] | None] = [None] * len(chunks)
    ctx = mp.get_context("spawn")  # no fork: the parent may hold threads (progress bar, TensorBoard, CodeCarbon)
    init = (sim.to_dict(), task.to_dict(), agent_name, target, configs, observer, os.getpid())
    with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init, initargs=init) as pool:
        futures = {pool.submit(_worker_run, c): k for k, c in enumerate(chunks)}
        for fut in cf.as_completed(futures):
            results[futures[fut]] = fut.result()
            if on_episode is not None:
                for r in results[futures[fut]] or []:
                    on_episode(r)
    return [r for rs in results for r in (rs or [])]
