"""Setting a FurnLift episode up on a backend: drawn anew (:func:`sample`) or replayed from a stored spec
(:func:`replay`), through :mod:`colman.sim.protocol` calls only.

Episode set-up (docs/task.md; Cordial Sync's ``rl_multi_agent/furnlift_episode_samplers.py`` read as facts):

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

The functions work on a :class:`~colman.tasks.furnlift.FurnLiftTask` (its backend, configs and episode state);
its ``start`` / ``sample`` / ``scene_digest`` methods call them.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from colman.errors import BackendError, DataError
from colman.tasks.episodes import EpisodeSpec
from colman.tasks.expert import ExpertPlanner
from colman.tasks.posegraph import ROTATIONS, PoseGraph, rotation_index
from colman.tasks.start_sampling import near_goal_nodes
from colman.tasks.targets import EpisodeDrawError, check_movable, draw_target, own_objects_only
from colman.tasks.targets import scene_object as _scene_object

if TYPE_CHECKING:  # furnlift.py imports this module: the task class is only a type here
    from colman.tasks.furnlift import FurnLiftTask

SCENE_TRIES = 10  # Cordial Sync's sampler: 10 set-up tries in a scene, then a new scene
FIXED_SET_TRIES = 20  # a fixed set's episode belongs to its scene (the reference's one-scene sampler retries there)


def reset_scene(task: FurnLiftTask, scene: str) -> None:
    task.backend.reset(scene)


def objects(task: FurnLiftTask) -> list[dict[str, Any]]:
    return task.backend.last_event.metadata["objects"]


def scene_types(task: FurnLiftTask) -> set[str]:
    return {o["objectType"] for o in objects(task)}


def scene_tv(task: FurnLiftTask, scene: str, attempt: int = 0) -> str:
    return _scene_object(objects(task), task.target, scene, attempt)


def reachable(task: FurnLiftTask) -> list[dict[str, float]]:
    ev = task.call("GetReachablePositions")
    pts = ev.metadata.get("actionReturn") or []
    if not pts:
        raise BackendError("the backend returned no reachable positions; the scene failed to load")
    return pts


def place_tv(task: FurnLiftTask, position: dict[str, float], rotation: dict[str, float]) -> str | None:
    ev = task.call("CreateObjectOnFloor", objectType=task.target, position=dict(position), rotation=dict(rotation))
    return ev.metadata.get("actionReturn") if task.ok(ev) else None


def teleport(task: FurnLiftTask, poses: Sequence[dict[str, float]]) -> bool:
    for order in ((0, 1), (1, 0)):  # the other agent may stand on the target cell: try the other order
        ok = True
        for i in order:
            p = poses[i]
            ev = task.call(
                "TeleportFull",
                agentId=i,
                position={"x": p["x"], "y": p["y"], "z": p["z"]},
                rotation={"x": 0.0, "y": p["rotation"], "z": 0.0},
                horizon=task.sim.horizon,
                standing=True,
            )
            ok = ok and task.ok(ev, i)
        if ok:
            return True
    return False


def grid_cells(task: FurnLiftTask, xs: Sequence[float], zs: Sequence[float]) -> list[tuple[int, int]]:
    """``task.cell(x, z)`` of each point, on whole arrays (an episode's set-up reads several hundred points):
    the same float64 arithmetic, and np.rint rounds halves to even as Python's round does."""
    ix = np.rint((np.asarray(xs, dtype=np.float64) - task._origin[0]) / task.grid).astype(np.int64)
    iz = np.rint((np.asarray(zs, dtype=np.float64) - task._origin[1]) / task.grid).astype(np.int64)
    return list(zip(ix.tolist(), iz.tolist(), strict=True))


def build(
    task: FurnLiftTask,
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
    task._origin = (
        p0["x"] - round(p0["x"] / task.grid) * task.grid,
        p0["z"] - round(p0["z"] / task.grid) * task.grid,
    )
    cells = set(grid_cells(task, [p["x"] for p in points], [p["z"] for p in points]))
    key = (memo_scene, task.tv_id, frozenset(cells)) if memo_scene is not None else None
    memo = task._memo.get(memo_scene) if memo_scene is not None else None
    if memo is not None and memo[0] == key:
        task.graph = memo[1]
        goal_poses = memo[2] if goal_poses is None else goal_poses
    else:
        task.graph = PoseGraph(cells, task.actions)
        memo = None
    asked = goal_poses is None
    if goal_poses is None:
        ev = task.call("GetPositionsObjectVisibleFrom", objectId=task.tv_id)
        goal_poses = []
        for pose in ev.metadata.get("actionReturn") or []:
            if abs(float(pose.get("horizon", task.sim.horizon)) - task.sim.horizon) > 1e-3:
                continue
            if abs(float(pose["rotation"]) / 90.0 - round(float(pose["rotation"]) / 90.0)) > 1e-3:
                continue
            goal_poses.append([round(float(pose["x"]), 4), round(float(pose["z"]), 4), float(pose["rotation"])])
    task.goal_poses = [list(g) for g in goal_poses]
    if memo_scene is not None and (memo is None or (asked and memo[2] is None)):
        # only goal poses the backend computed are reused (a stored episode's may come from another version)
        task._memo[memo_scene] = (key, task.graph, [list(g) for g in task.goal_poses] if asked else None)
    goals = []
    index = task.graph.index
    poses = task.goal_poses
    for c, (_, _, rot) in zip(grid_cells(task, [g[0] for g in poses], [g[1] for g in poses]), poses, strict=True):
        ci = index.get(c)
        if ci is not None:
            goals.append(ci * 4 + rotation_index(rot))
    task.expert = ExpertPlanner(task.graph, goals, task.task.min_pickup_distance, task.actions)
    tv = task.tv_object()["position"]
    # Cordial Sync's FurnLiftNApartStateEpisode rounds the TV centre to 2 decimals before MD-SPL's m and the final distance are measured from it
    task.tv_xz = (round(float(tv["x"]), 2), round(float(tv["z"]), 2))


def replay(task: FurnLiftTask, spec: EpisodeSpec) -> None:
    """Replay a stored episode exactly (DataError when the scene no longer matches it)."""
    task.target = spec.target
    reset_scene(task, spec.scene)
    if spec.scene_type == "dynamic":
        if spec.tv is None:
            raise DataError(f"dynamic episode {spec.index} of {spec.scene} has no TV placement; regenerate the file")
        task.call("DisableAllObjectsOfType", objectType=task.target)
        tv_id = place_tv(task, spec.tv["position"], spec.tv["rotation"])
        if tv_id is None:
            raise DataError(
                f"episode {spec.index} of {spec.scene}: the {task.target} no longer fits where the file puts it; "
                "the scene changed, regenerate the episode file"
            )
        task.tv_id = tv_id
    else:
        task.tv_id = scene_tv(task, spec.scene)
        own = spec.extra.get("target_object")  # a static scene's other object of the class (see sample)
        if own is not None:
            ids = {o["objectId"] for o in objects(task)}
            if own not in ids:
                raise DataError(
                    f"episode {spec.index} of {spec.scene}: its {task.target} {own} is not in the scene any "
                    "more; regenerate the episode file"
                )
            task.tv_id = str(own)
    build(task, reachable(task), spec.extra.get("goals"), spec.scene if spec.scene_type == "static" else None)
    if not teleport(task, spec.agents):
        raise DataError(
            f"episode {spec.index} of {spec.scene}: a start pose is not reachable any more; regenerate the episode file"
        )
    task.begin(spec)
    if task.optimal_joint_steps is None:
        raise DataError(
            f"episode {spec.index} of {spec.scene} has no reachable goal pair in this scene; "
            "regenerate the episode file"
        )


def sample(task: FurnLiftTask, scene: str, rng: np.random.Generator, *, index: int = -1, seed: Sequence[int] = (),
           tries: int = SCENE_TRIES) -> EpisodeSpec:  # fmt: skip
    """Draw and start a new episode in ``scene`` (the same ``rng`` state gives the same episode): ``tries`` TV
    placements (static: set-ups), each with ``sample_tries`` start draws, then EpisodeDrawError."""
    own_only = own_objects_only(task.task.scene_type, task.sim.backend)
    if own_only and len(task.task.targets) > 1:
        reset_scene(task, scene)  # the scene offers only the classes it has
    task.target = draw_target(task.task.targets, rng, (lambda: scene_types(task)) if own_only else None)
    for attempt in range(tries):
        reset_scene(task, scene)
        tv: dict[str, dict[str, float]] | None = None
        if task.task.scene_type == "dynamic":
            if own_only:
                check_movable(objects(task), task.target, scene, task.sim.backend)
            task.call("DisableAllObjectsOfType", objectType=task.target)
            floor = reachable(task)
            spot = floor[int(rng.integers(len(floor)))]
            rot = {"x": 0.0, "y": float(ROTATIONS[int(rng.integers(4))]), "z": 0.0}
            tv_id = place_tv(task, {"x": spot["x"], "y": spot["y"], "z": spot["z"]}, rot)
            if tv_id is None:
                continue
            task.tv_id = tv_id
            obj = task.tv_object()
            tv = {
                "position": {k: float(v) for k, v in obj["position"].items()},
                "rotation": {k: float(v) for k, v in obj["rotation"].items()},
            }
        else:
            task.tv_id = scene_tv(task, scene, attempt)
        points = reachable(task)
        if len(points) < 2:
            continue
        # before the agents move, as when the episode is replayed
        build(task, points, memo_scene=scene if task.task.scene_type == "static" else None)
        near = task.task.max_start_steps
        by_cell = {task.cell(p["x"], p["z"]): k for k, p in enumerate(points)} if near else {}
        for _ in range(task.task.sample_tries):
            if near:  # easy episodes: starts within `near` joint steps of a valid goal pair
                nodes = near_goal_nodes(task.graph, task.expert.goals, task.expert.valid, near, rng)
                if nodes is None:
                    continue
                picks = [(by_cell[task.graph.cell_of(n)], ROTATIONS[n % 4]) for n in nodes]
            else:
                i, j = rng.choice(len(points), size=2, replace=False)
                picks = [(int(k), ROTATIONS[int(rng.integers(4))]) for k in (i, j)]
            poses = [
                {
                    "x": float(points[k]["x"]),
                    "y": float(points[k]["y"]),
                    "z": float(points[k]["z"]),
                    "rotation": float(rot),
                    "horizon": float(task.sim.horizon),
                }
                for k, rot in picks
            ]
            if not teleport(task, poses):
                continue
            spec = EpisodeSpec(
                scene=scene,
                scene_type=task.task.scene_type,
                agents=tuple(poses),
                tv=tv,
                index=index,
                seed=tuple(seed),
                target=task.target,
            )
            task.begin(spec)
            if task.optimal_joint_steps is not None and (not near or task.optimal_joint_steps <= near):
                extra = {
                    "initial_manhattan_steps": task.initial_steps(),
                    "optimal_joint_steps": task.optimal_joint_steps,
                    "goals": task.goal_poses,  # replaying skips GetPositionsObjectVisibleFrom
                }
                if task.task.scene_type == "static" and task.tv_id != scene_tv(task, scene):
                    extra["target_object"] = task.tv_id  # not the first of its class: the replay needs it
                task.spec = spec = EpisodeSpec(**{**spec.__dict__, "extra": extra})
                return spec
    near = f" within {task.task.max_start_steps} steps of the starts" if task.task.max_start_steps else ""
    raise EpisodeDrawError(
        f"could not draw a FurnLift episode in {scene}: no reachable pair of {task.target}-visible poses "
        f"{task.task.min_pickup_distance}+ grid steps apart{near} in {tries} tries; lower "
        "--min-pickup-distance" + (" or raise --max-start-steps" if near else "") + ", or leave this scene out"
    )


def scene_digest(task: FurnLiftTask, scene: str) -> str:
    """Fingerprint of a scene as the backend builds it (reachable cells and objects): stale episode files show."""
    reset_scene(task, scene)
    objs = sorted(
        (o["objectId"], o["objectType"], round(o["position"]["x"], 3), round(o["position"]["z"], 3))
        for o in task.backend.last_event.metadata["objects"]
    )
    pts = sorted((round(p["x"], 3), round(p["z"], 3)) for p in reachable(task))
    return hashlib.sha1(json.dumps([objs, pts]).encode()).hexdigest()[:16]
