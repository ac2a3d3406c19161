"""One FurnLift episode on a backend: reading its state, stepping it, its expert and its metrics.

Talks to the simulator only through :mod:`colman.sim.protocol`, so it runs on the embedded simulator and on
AI2-THOR alike. Setting an episode up (sampled or replayed) is :mod:`colman.tasks.episode_setup`'s.

A joint step runs the pickup rule of :mod:`colman.tasks.rules` on the state before the step; when it does not
lift the TV, agent 0's action runs, then agent 1's (Pickups and Passes never reach the simulator).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from colman.config import SimConfig, TaskConfig
from colman.errors import BackendError, ConfigError
from colman.tasks.episode_setup import FIXED_SET_TRIES, SCENE_TRIES, replay, sample, scene_digest
from colman.tasks.episodes import EpisodeSpec
from colman.tasks.metrics import episode_metrics, initial_manhattan_steps
from colman.tasks.posegraph import Cell, PoseGraph, rotation_index
from colman.tasks.rules import PASS, PICKUP, EpisodeCounters, RewardRules, StepOutcome, action_names, judge_step
from colman.tasks.rules import pickup_conditions as _conditions
from colman.tasks.targets import EpisodeDrawError, TargetAbsentError

__all__ = ["FIXED_SET_TRIES", "SCENE_TRIES", "EpisodeDrawError", "FurnLiftTask", "TargetAbsentError"]

TV = "Television"


class FurnLiftTask:
    """The FurnLift rules over one backend; one episode at a time."""

    def __init__(self, backend: Any, sim: SimConfig, task: TaskConfig) -> None:
        if sim.agents != 2:
            raise ConfigError(f"FurnLift needs 2 agents, sim.agents = {sim.agents}; pass --agents 2")
        if sim.rotate_step != 90:
            raise ConfigError(
                f"FurnLift turns in 90 degree steps, sim.rotate_step = {sim.rotate_step}; pass --rotate-step 90"
            )
        self.backend, self.sim, self.task = backend, sim, task
        self.actions = action_names(task.action_set)
        self.rules = RewardRules.from_config(task)
        self.n_agents = 2
        self.grid = sim.grid_size
        self.spec: EpisodeSpec | None = None
        self.done = True
        self.counters = EpisodeCounters(2)
        self.last_outcome: StepOutcome | None = None
        self.target = task.targets[0]  # the current episode's target class
        self.tv_id = ""  # the target object of the current episode
        self._tv_at = 0  # index of the TV in the objects list when last found (object ids are unique)
        # static scene -> (key, pose graph, goal poses computed by the backend or None): see episode_setup.build
        self._memo: dict[str, tuple[Any, PoseGraph, list[list[float]] | None]] = {}
        # (event, graph, TV, nodes, visibility, conditions) of the state last read: a step, the expert and the
        # infos all ask about the same state (see _read)
        self._seen: tuple[Any, ...] | None = None
        self._vis: tuple[Any, str, tuple[bool, bool]] | None = None  # (event, TV, visible to each): visible()

    # ---- reading the backend ----------------------------------------------------------------------
    def _event(self, i: int) -> Any:
        return self.backend.last_event.events[i]

    def call(self, action: str, **kwargs: Any) -> Any:
        self._seen = self._vis = None
        ev = self.backend.step(action=action, **kwargs)
        return ev

    def ok(self, ev: Any, i: int = 0) -> bool:
        return bool(ev.events[i].metadata.get("lastActionSuccess", ev.metadata.get("lastActionSuccess")))

    def agent_xz(self, i: int) -> tuple[float, float]:
        p = self._event(i).metadata["agent"]["position"]
        return float(p["x"]), float(p["z"])

    def agent_node(self, i: int) -> int:
        a = self._event(i).metadata["agent"]
        return self.graph.node(self.cell(a["position"]["x"], a["position"]["z"]), rotation_index(a["rotation"]["y"]))

    def cell(self, x: float, z: float) -> Cell:
        return (
            int(round((float(x) - self._origin[0]) / self.grid)),
            int(round((float(z) - self._origin[1]) / self.grid)),
        )

    def tv_visible(self, i: int) -> bool:
        ev = self._event(i)
        fast = getattr(ev, "object_visible", None)  # the embedded simulator answers without its objects list
        if fast is not None:
            return bool(fast(self.tv_id))
        objects = ev.metadata["objects"]
        j = self._tv_at  # where the TV was last time: a backend keeps its objects' order from step to step
        if j < len(objects) and objects[j]["objectId"] == self.tv_id:
            return bool(objects[j]["visible"])
        for j, o in enumerate(objects):
            if o["objectId"] == self.tv_id:
                self._tv_at = j
                return bool(o["visible"])
        return False

    def _read(self) -> tuple[Any, ...]:
        """(event, graph, TV, agents' nodes, TV visible to each, pickup conditions) of the backend's current event.

        Read once per event: a joint step judges the state before it, the expert acts on that same state, and the
        env's infos read the visibility after it, so each state used to be read three times. Keyed by the event
        object (a backend makes a new one per action; the task forgets the state whenever it acts itself) and by
        the graph and the TV, which a new episode's set-up changes."""
        ev, graph = self.backend.last_event, getattr(self, "graph", None)
        seen = self._seen
        if seen is not None and seen[0] is ev and seen[1] is graph and seen[2] == self.tv_id:
            return seen
        nodes = (self.agent_node(0), self.agent_node(1))
        visible = self._visibility()
        cells = [graph.cell_of(n) for n in nodes]
        cond = _conditions(visible, cells, self.task.min_pickup_distance)
        self._seen = (ev, graph, self.tv_id, nodes, visible, cond)
        return self._seen

    def conditions(self) -> Any:
        return self._read()[5]

    def visible(self, i: int) -> bool:
        """tv_visible(i) of the current state, read once per event (see _read; the poses are not needed)."""
        return self._visibility()[i]

    def _visibility(self) -> tuple[bool, bool]:
        ev = self.backend.last_event
        seen = self._vis
        if seen is not None and seen[0] is ev and seen[1] == self.tv_id:
            return seen[2]
        visible = (self.tv_visible(0), self.tv_visible(1))
        self._vis = (ev, self.tv_id, visible)
        return visible

    def frames(self) -> list[np.ndarray]:
        return [self._event(i).frame for i in range(2)]

    def tv_object(self) -> dict[str, Any]:
        for o in self.backend.last_event.events[0].metadata["objects"]:
            if o["objectId"] == self.tv_id:
                return o
        scene = self.backend.last_event.metadata.get("sceneName", "?")
        raise BackendError(f"the TV {self.tv_id} is not among the objects of scene {scene}; the backend lost it")

    def begin(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.done = False
        self.counters = EpisodeCounters(2)
        self.last_outcome = None
        self.starts = [self.agent_xz(i) for i in range(2)]
        self.start_nodes = [self.agent_node(i) for i in range(2)]
        self.optimal_joint_steps = self.expert.optimal_joint_steps(self.start_nodes)

    # ---- set-up (colman.tasks.episode_setup) ----------------------------------------------------------
    def start(self, spec: EpisodeSpec) -> None:
        """Replay a stored episode exactly (DataError when the scene no longer matches it)."""
        replay(self, spec)

    def sample(self, scene: str, rng: np.random.Generator, *, index: int = -1, seed: Sequence[int] = (),
               tries: int = SCENE_TRIES) -> EpisodeSpec:  # fmt: skip
        """Draw and start a new episode in ``scene`` (the same ``rng`` state gives the same episode): ``tries`` TV
        placements (static: set-ups), each with ``sample_tries`` start draws, then EpisodeDrawError."""
        return sample(self, scene, rng, index=index, seed=seed, tries=tries)

    def scene_digest(self, scene: str) -> str:
        """Fingerprint of a scene as the backend builds it (reachable cells and objects): stale episode files show."""
        return scene_digest(self, scene)

    # ---- stepping ---------------------------------------------------------------------------------
    def step(self, actions: Sequence[str]) -> StepOutcome:
        """One joint step with action names; returns its outcome (``self.done`` tells whether the episode ended)."""
        if self.done:
            raise RuntimeError("step() after the episode ended; call start() or sample() first")
        cond = self.conditions()
        moved: list[bool | None] = [None, None]
        if cond.hold and all(a == PICKUP for a in actions):
            obj = self.tv_object()
            pos = dict(obj["position"])
            pos["y"] = float(pos["y"]) + self.task.pickup_height
            self.call("TeleportObject", objectId=self.tv_id, position=pos)
        else:
            for i, a in enumerate(actions):
                if a == PICKUP:
                    continue
                if a == PASS:
                    moved[i] = True
                    continue
                moved[i] = self.ok(self.call(a, agentId=i), i)
        out = judge_step(actions, cond, moved, self.rules)
        self.counters.add(out)
        self.last_outcome = out
        self.done = out.lifted or self.counters.agent_steps >= self.task.max_agent_steps
        return out

    @property
    def truncated(self) -> bool:
        return self.done and not self.counters.lifted

    def expert_actions(self) -> tuple[str, str] | None:
        """The expert's joint action now (None when no valid goal pair is reachable any more)."""
        seen = self._read()
        nodes, hold = list(seen[3]), seen[5].hold
        acts = self.expert.actions_for(nodes, hold)
        if not hold and self.expert.best_pair(nodes) is None:
            return None
        return acts

    # ---- metrics ----------------------------------------------------------------------------------
    def initial_steps(self) -> float:
        return initial_manhattan_steps(self.starts, self.tv_xz, self.grid)

    def metrics(self) -> dict[str, Any]:
        """The episode's metric record (see :func:`colman.tasks.metrics.episode_metrics`)."""
        c = self.counters
        counters = {
            k: getattr(c, k)
            for k in (
                "missed_pickups",
                "failed_pickups",
                "failed_pickups_distance",
                "failed_pickups_visibility",
                "failed_actions",
                "failed_moves",
            )
        }
        rec = episode_metrics(
            success=c.lifted,
            starts=self.starts,
            ends=[self.agent_xz(i) for i in range(2)],
            tv=self.tv_xz,
            agent_steps=c.agent_steps,
            returns=c.returns,
            grid_size=self.grid,
            counters=counters,
        )
        rec["target"] = self.target
        opt = self.optimal_joint_steps
        rec["optimal_agent_steps"] = None if opt is None else 2 * (opt + 1)
        return rec
