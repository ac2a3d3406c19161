"""One FurnLift episode on a backend: setting it up (sampled or replayed), stepping it, its expert and its metrics.

Talks to the simulator only through :mod:`colman.sim.protocol`, so it runs on the embedded simulator and on
AI2-THOR alike. Episode set-up (docs/task.md; Cordial Sync's ``rl_multi_agent/furnlift_episode_samplers.py`` read as facts):

0. the episode's target class is drawn from ``task.targets`` (``--target``; only when it lists more than one,
   so the paper's Television-only task draws exactly what it drew before targets existed). "The TV" below is
   the target object, whatever its class;
1. ``reset(scene)``; dynamic scenes: ``DisableAllObjectsOfType <target>``, then ``CreateObjectOnFloor`` at a
   floor spot colman draws from the reachable cells (so that a stored episode replays exactly);
   static scenes keep the scene's own object of the class (a scene without one: EpisodeDrawError);
2. ``GetReachablePositions`` -> the grid cells; two distinct start cells and rotations are drawn and the agents
   are teleported there;
3. ``GetPositionsObjectVisibleFrom`` the TV -> goal poses (on reachable cells, at the 4 rotations, at the camera
   horizon); the episode is kept when some goal pair >= ``min_pickup_distance`` apart is reachable by both agents,
   otherwise new starts are drawn (``sample_tries`` times), then a new TV spot. With
   ``max_start_steps`` K > 0 (easy episodes, :mod:`colman.tasks.start_sampling`) the starts are drawn within K
   joint steps of a random valid goal pair instead.

A scene gets ``SCENE_TRIES`` = 10 tries (TV placements with their start draws), as in Cordial Sync's sampler, then
:class:`EpisodeDrawError`: training (``FurnLiftEnv.reset``) moves to a new scene; a fixed set stays in its scene.

A joint step runs the pickup rule of :mod:`colman.tasks.rules` on the state before the step; when it does not
lift the TV, agent 0's action runs, then agent 1's (Pickups and Passes never reach the simulator).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from colman.config import SimConfig, TaskConfig
from colman.errors import BackendError, ConfigError, DataError
from colman.tasks.episodes import EpisodeSpec
from colman.tasks.expert import ExpertPlanner
from colman.tasks.metrics import episode_metrics
from colman.tasks.posegraph import ROTATIONS, Cell, PoseGraph, rotation_index
from colman.tasks.rules import PASS, PICKUP, EpisodeCounters, RewardRules, StepOutcome, action_names, judge_step
from colman.tasks.rules import pickup_conditions as _conditions
from colman.tasks.start_sampling import near_goal_nodes
from colman.tasks.targets import EpisodeDrawError, TargetAbsentError, check_movable, draw_target, own_objects_only
from colman.tasks.targets import scene_object as _scene_object

__all__ = ["EpisodeDrawError", "FurnLiftTask", "TargetAbsentError"]

TV = "Television"
SCENE_TRIES = 10  # Cordial Sync's sampler: 10 set-up tries in a scene, then a new scene
FIXED_SET_TRIES = 20  # a fixed set's episode belongs to its scene (the reference's one-scene sampler retries there)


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
        # static scene -> (key, pose graph, goal poses computed by the backend or None): see _build
        self._memo: dict[str, tuple[Any, PoseGraph, list[list[float]] | None]] = {}

    # ---- reading the backend ----------------------------------------------------------------------
    def _event(self, i: int) -> Any:
        return self.backend.last_event.events[i]

    def _call(self, action: str, **kwargs: Any) -> Any:
        ev = self.backend.step(action=action, **kwargs)
        return ev

    def _ok(self, ev: Any, i: int = 0) -> bool:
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
        for o in self._event(i).metadata["objects"]:
            if o["objectId"] == self.tv_id:
                return bool(o["visible"])
        return False

    def conditions(self) -> Any:
        cells = [self.graph.cell_of(self.agent_node(i)) for i in range(2)]
        return _conditions([self.tv_visible(i) for i in range(2)], cells, self.task.min_pickup_distance)

    def frames(self) -> list[np.ndarray]:
        return [self._event(i).frame for i in range(2)]

    def _tv_object(self) -> dict[str, Any]:
        for o in self.backend.last_event.events[0].metadata["objects"]:
            if o["objectId"] == self.tv_id:
                return o
        scene = self.backend.last_event.metadata.get("sceneName", "?")
        raise BackendError(f"the TV {self.tv_id} is not among the objects of scene {scene}; the backend lost it")

    # ---- set-up -----------------------------------------------------------------------------------
    def _reset_scene(self, scene: str) -> None:
        self.backend.reset(scene)

    def _objects(self) -> list[dict[str, Any]]:
        return self.backend.last_event.metadata["objects"]

    def _scene_types(self) -> set[str]:
        return {o["objectType"] for o in self._objects()}

    def _scene_tv(self, scene: str, attempt: int = 0) -> str:
        return _scene_object(self._objects(), self.target, scene, attempt)

    def _reachable(self) -> list[dict[str, float]]:
        ev = self._call("GetReachablePositions")
        pts = ev.metadata.get("actionReturn") or []
        if not pts:
            raise BackendError("the backend returned no reachable positions; the scene failed to load")
        return pts

    def _place_tv(self, position: dict[str, float], rotation: dict[str, float]) -> str | None:
        ev = self._call("CreateObjectOnFloor", objectType=self.target, position=dict(position), rotation=dict(rotation))
        return ev.metadata.get("actionReturn") if self._ok(ev) else None

    def _teleport(self, poses: Sequence[dict[str, float]]) -> bool:
        for order in ((0, 1), (1, 0)):  # the other agent may stand on the target cell: try the other order
            ok = True
            for i in order:
                p = poses[i]
                ev = self._call(
                    "TeleportFull",
                    agentId=i,
                    position={"x": p["x"], "y": p["y"], "z": p["z"]},
                    rotation={"x": 0.0, "y": p["rotation"], "z": 0.0},
                    horizon=self.sim.horizon,
                    standing=True,
                )
                ok = ok and self._ok(ev, i)
            if ok:
                return True
        return False

    def _build(
        self,
        points: list[dict[str, float]],
        goal_poses: Sequence[Sequence[float]] | None = None,
        memo_scene: str | None = None,
    ) -> None:
        """Grid, pose graph, goal poses and expert for the current TV placement.

        goal_poses: [[x, z, rotation], ...] stored with a fixed episode; None asks the backend
        (``GetPositionsObjectVisibleFrom``, by far the costliest call of an episode's set-up).
        memo_scene: a static scene just reset (its own TV, agents not moved yet): the pose graph and goal poses
        are the same every time, so they are kept per scene (keyed by the TV and the reachable cells) and reused.
        """
        p0 = points[0]
        self._origin = (
            p0["x"] - round(p0["x"] / self.grid) * self.grid,
            p0["z"] - round(p0["z"] / self.grid) * self.grid,
        )
        cells = {self.cell(p["x"], p["z"]) for p in points}
        key = (memo_scene, self.tv_id, frozenset(cells)) if memo_scene is not None else None
        memo = self._memo.get(memo_scene) if memo_scene is not None else None
        if memo is not None and memo[0] == key:
            self.graph = memo[1]
            goal_poses = memo[2] if goal_poses is None else goal_poses
        else:
            self.graph = PoseGraph(cells, self.actions)
            memo = None
        asked = goal_poses is None
        if goal_poses is None:
            ev = self._call("GetPositionsObjectVisibleFrom", objectId=self.tv_id)
            goal_poses = []
            for pose in ev.metadata.get("actionReturn") or []:
                if abs(float(pose.get("horizon", self.sim.horizon)) - self.sim.horizon) > 1e-3:
                    continue
                if abs(float(pose["rotation"]) / 90.0 - round(float(pose["rotation"]) / 90.0)) > 1e-3:
                    continue
                goal_poses.append([round(float(pose["x"]), 4), round(float(pose["z"]), 4), float(pose["rotation"])])
        self.goal_poses = [list(g) for g in goal_poses]
        if memo_scene is not None and (memo is None or (asked and memo[2] is None)):
            # only goal poses the backend computed are reused (a stored episode's may come from another version)
            self._memo[memo_scene] = (key, self.graph, [list(g) for g in self.goal_poses] if asked else None)
        goals = []
        for x, z, rot in self.goal_poses:
            c = self.cell(x, z)
            if self.graph.has_cell(c):
                goals.append(self.graph.node(c, rotation_index(rot)))
        self.expert = ExpertPlanner(self.graph, goals, self.task.min_pickup_distance, self.actions)
        tv = self._tv_object()["position"]
        # Cordial Sync's FurnLiftNApartStateEpisode rounds the TV centre to 2 decimals before MD-SPL's m and the final distance are measured from it
        self.tv_xz = (round(float(tv["x"]), 2), round(float(tv["z"]), 2))

    def _begin(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.done = False
        self.counters = EpisodeCounters(2)
        self.last_outcome = None
        self.starts = [self.agent_xz(i) for i in range(2)]
        self.start_nodes = [self.agent_node(i) for i in range(2)]
        self.optimal_joint_steps = self.expert.optimal_joint_steps(self.start_nodes)

    def start(self, spec: EpisodeSpec) -> None:
        """Replay a stored episode exactly (DataError when the scene no longer matches it)."""
        self.target = spec.target
        self._reset_scene(spec.scene)
        if spec.scene_type == "dynamic":
            if spec.tv is None:
                raise DataError(
                    f"dynamic episode {spec.index} of {spec.scene} has no TV placement; regenerate the file"
                )
            self._call("DisableAllObjectsOfType", objectType=self.target)
            tv_id = self._place_tv(spec.tv["position"], spec.tv["rotation"])
            if tv_id is None:
                raise DataError(
                    f"episode {spec.index} of {spec.scene}: the {self.target} no longer fits where the file puts it; "
                    "the scene changed, regenerate the episode file"
                )
            self.tv_id = tv_id
        else:
            self.tv_id = self._scene_tv(spec.scene)
            own = spec.extra.get("target_object")  # a static scene's other object of the class (see sample)
            if own is not None:
                ids = {o["objectId"] for o in self._objects()}
                if own not in ids:
                    raise DataError(
                        f"episode {spec.index} of {spec.scene}: its {self.target} {own} is not in the scene any "
                        "more; regenerate the episode file"
                    )
                self.tv_id = str(own)
        self._build(self._reachable(), spec.extra.get("goals"), spec.scene if spec.scene_type == "static" else None)
        if not self._teleport(spec.agents):
            raise DataError(
                f"episode {spec.index} of {spec.scene}: a start pose is not reachable any more; "
                "regenerate the episode file"
            )
        self._begin(spec)
        if self.optimal_joint_steps is None:
            raise DataError(
                f"episode {spec.index} of {spec.scene} has no reachable goal pair in this scene; "
                "regenerate the episode file"
            )

    def sample(self, scene: str, rng: np.random.Generator, *, index: int = -1, seed: Sequence[int] = (),
               tries: int = SCENE_TRIES) -> EpisodeSpec:  # fmt: skip
        """Draw and start a new episode in ``scene`` (the same ``rng`` state gives the same episode): ``tries`` TV
        placements (static: set-ups), each with ``sample_tries`` start draws, then EpisodeDrawError."""
        own_only = own_objects_only(self.task.scene_type, self.sim.backend)
        if own_only and len(self.task.targets) > 1:
            self._reset_scene(scene)  # the scene offers only the classes it has
        self.target = draw_target(self.task.targets, rng, self._scene_types if own_only else None)
        for attempt in range(tries):
            self._reset_scene(scene)
            tv: dict[str, dict[str, float]] | None = None
            if self.task.scene_type == "dynamic":
                if own_only:
                    check_movable(self._objects(), self.target, scene, self.sim.backend)
                self._call("DisableAllObjectsOfType", objectType=self.target)
                floor = self._reachable()
                spot = floor[int(rng.integers(len(floor)))]
                rot = {"x": 0.0, "y": float(ROTATIONS[int(rng.integers(4))]), "z": 0.0}
                tv_id = self._place_tv({"x": spot["x"], "y": spot["y"], "z": spot["z"]}, rot)
                if tv_id is None:
                    continue
                self.tv_id = tv_id
                obj = self._tv_object()
                tv = {
                    "position": {k: float(v) for k, v in obj["position"].items()},
                    "rotation": {k: float(v) for k, v in obj["rotation"].items()},
                }
            else:
                self.tv_id = self._scene_tv(scene, attempt)
            points = self._reachable()
            if len(points) < 2:
                continue
            # before the agents move, as when the episode is replayed
            self._build(points, memo_scene=scene if self.task.scene_type == "static" else None)
            near = self.task.max_start_steps
            by_cell = {self.cell(p["x"], p["z"]): k for k, p in enumerate(points)} if near else {}
            for _ in range(self.task.sample_tries):
                if near:  # easy episodes: starts within `near` joint steps of a valid goal pair
                    nodes = near_goal_nodes(self.graph, self.expert.goals, self.expert.valid, near, rng)
                    if nodes is None:
                        continue
                    picks = [(by_cell[self.graph.cell_of(n)], ROTATIONS[n % 4]) for n in nodes]
                else:
                    i, j = rng.choice(len(points), size=2, replace=False)
                    picks = [(int(k), ROTATIONS[int(rng.integers(4))]) for k in (i, j)]
                poses = [
                    {
                        "x": float(points[k]["x"]),
                        "y": float(points[k]["y"]),
                        "z": float(points[k]["z"]),
                        "rotation": float(rot),
                        "horizon": float(self.sim.horizon),
                    }
                    for k, rot in picks
                ]
                if not self._teleport(poses):
                    continue
                spec = EpisodeSpec(
                    scene=scene,
                    scene_type=self.task.scene_type,
                    agents=tuple(poses),
                    tv=tv,
                    index=index,
                    seed=tuple(seed),
                    target=self.target,
                )
                self._begin(spec)
                if self.optimal_joint_steps is not None and (not near or self.optimal_joint_steps <= near):
                    extra = {
                        "initial_manhattan_steps": self.initial_steps(),
                        "optimal_joint_steps": self.optimal_joint_steps,
                        "goals": self.goal_poses,  # replaying skips GetPositionsObjectVisibleFrom
                    }
                    if self.task.scene_type == "static" and self.tv_id != self._scene_tv(scene):
                        extra["target_object"] = self.tv_id  # not the first of its class: the replay needs it
                    self.spec = spec = EpisodeSpec(**{**spec.__dict__, "extra": extra})
                    return spec
        near = f" within {self.task.max_start_steps} steps of the starts" if self.task.max_start_steps else ""
        raise EpisodeDrawError(
            f"could not draw a FurnLift episode in {scene}: no reachable pair of {self.target}-visible poses "
            f"{self.task.min_pickup_distance}+ grid steps apart{near} in {tries} tries; lower "
            "--min-pickup-distance" + (" or raise --max-start-steps" if near else "") + ", or leave this scene out"
        )

    def scene_digest(self, scene: str) -> str:
        """Fingerprint of a scene as the backend builds it (reachable cells and objects): stale episode files show."""
        self._reset_scene(scene)
        objs = sorted(
            (o["objectId"], o["objectType"], round(o["position"]["x"], 3), round(o["position"]["z"], 3))
            for o in self.backend.last_event.metadata["objects"]
        )
        pts = sorted((round(p["x"], 3), round(p["z"], 3)) for p in self._reachable())
        return hashlib.sha1(json.dumps([objs, pts]).encode()).hexdigest()[:16]

    # ---- stepping ---------------------------------------------------------------------------------
    def step(self, actions: Sequence[str]) -> StepOutcome:
        """One joint step with action names; returns its outcome (``self.done`` tells whether the episode ended)."""
        if self.done:
            raise RuntimeError("step() after the episode ended; call start() or sample() first")
        cond = self.conditions()
        moved: list[bool | None] = [None, None]
        if cond.hold and all(a == PICKUP for a in actions):
            obj = self._tv_object()
            pos = dict(obj["position"])
            pos["y"] = float(pos["y"]) + self.task.pickup_height
            self._call("TeleportObject", objectId=self.tv_id, position=pos)
        else:
            for i, a in enumerate(actions):
                if a == PICKUP:
                    continue
                if a == PASS:
                    moved[i] = True
                    continue
                moved[i] = self._ok(self._call(a, agentId=i), i)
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
        nodes = [self.agent_node(i) for i in range(2)]
        hold = self.conditions().hold
        acts = self.expert.actions_for(nodes, hold)
        if not hold and self.expert.best_pair(nodes) is None:
            return None
        return acts

    # ---- metrics ----------------------------------------------------------------------------------
    def initial_steps(self) -> float:
        from colman.tasks.metrics import initial_manhattan_steps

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
