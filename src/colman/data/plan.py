"""What to collect in one scene, and collecting one shard of it through the backend protocol.

The plan is a pure function of (seed, scene, reachable positions, settings): the moving agent's positions are a
seeded sample of the reachable positions, cut into shards of ``shard_positions``; each shard also places the
static agent at its own seeded reachable pose. Because every shard starts with teleports, any shard can be
collected on its own, in any order, by any worker; this is what makes resuming exact (no replay, no holes,
no duplicates).

At each position the moving agent (agent 0) looks in ``turns`` headings 360/turns degrees apart (12 x 30 as in
the paper): the frame after the teleport (heading 0), then one after each of turns-1 RotateRight steps. The static agent (agent 1) stands still and is rendered, so it is
in the moving agent's view whenever it is in its field of view. The public COLMAN code also stepped the moving
agent MoveAhead/MoveBack/MoveLeft/MoveRight from each position before turning; visiting sampled positions covers
the same poses without the near-duplicate frames of neighbouring cells.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from colman.data.labels import frame_labels, pose_of, scene_objects
from colman.errors import BackendError

MOVING, STATIC = 0, 1
STATIC_ROTATIONS = (0, 90, 180, 270)


@dataclass(frozen=True)
class ShardPlan:
    scene: str
    index: int
    positions: tuple[tuple[int, tuple[float, float, float]], ...]  # (position number in the scene, (x, y, z))
    static_candidates: tuple[tuple[tuple[float, float, float], int], ...]  # static agent poses to try, in order


def _key(p: dict[str, float]) -> tuple[float, float, float]:
    return (round(float(p["x"]), 4), round(float(p["y"]), 4), round(float(p["z"]), 4))


def plan_scene(
    scene: str, reachable: Sequence[dict[str, float]], *, seed: int, positions: int, shard_positions: int
) -> list[ShardPlan]:
    """The scene's shards. positions: how many the moving agent visits (0 = all reachable, at most all but one)."""
    cells = sorted({_key(p) for p in reachable})
    if len(cells) < 2:
        raise BackendError(f"scene {scene} has {len(cells)} reachable position(s); two agents need at least 2")
    rng = random.Random(f"colman-collect:{seed}:{scene}")
    order = cells[:]
    rng.shuffle(order)
    n = len(cells) - 1 if positions == 0 else min(positions, len(cells) - 1)
    visits = list(enumerate(order[:n]))
    plans = []
    for k in range(0, n, shard_positions):
        chunk = tuple(visits[k : k + shard_positions])
        taken = {c for _, c in chunk}
        srng = random.Random(f"colman-collect:{seed}:{scene}:static:{k // shard_positions}")
        free = [c for c in cells if c not in taken]
        srng.shuffle(free)
        cands = tuple((c, srng.choice(STATIC_ROTATIONS)) for c in free[:8])
        plans.append(ShardPlan(scene, k // shard_positions, chunk, cands))
    return plans


def _teleport(backend: Any, agent: int, cell: tuple[float, float, float], rotation: float, horizon: float) -> Any:
    return backend.step(
        action="TeleportFull",
        position={"x": cell[0], "y": cell[1], "z": cell[2]},
        rotation={"x": 0.0, "y": float(rotation), "z": 0.0},
        horizon=horizon,
        standing=True,
        agentId=agent,
    )


def collect_shard(
    backend: Any,
    plan: ShardPlan,
    *,
    turns: int,
    size: int,
    horizon: float,
    tick: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, list[dict[str, Any]], dict[str, Any]]:
    """Collect one shard: (frames uint8 (N, size, size, 3), per-frame metadata, shard-level metadata).

    tick(n) is called after each position with the number of frames it gave.
    """
    step_deg = 360.0 / turns
    # Every shard starts from a freshly loaded scene, so its frames do not depend on which shards the same
    # worker collected before (a resumed collection gets byte-identical shards).
    backend.reset(plan.scene)
    static_pose: dict[str, float] | None = None
    for scell, srot in plan.static_candidates:
        if _teleport(backend, STATIC, scell, srot, horizon).metadata.get("lastActionSuccess", False):
            static_pose = pose_of(backend.last_event.events[STATIC].metadata)
            break
    if static_pose is None:
        raise BackendError(f"{plan.scene}: could not place the static agent at any of its planned poses")
    frames = np.empty((len(plan.positions) * turns, size, size, 3), dtype=np.uint8)
    metas: list[dict[str, Any]] = []
    skipped: list[int] = []
    objects: list[dict[str, Any]] | None = None
    for pos_no, cell in plan.positions:
        tele = _teleport(backend, MOVING, cell, 0.0, horizon)
        if not tele.metadata.get("lastActionSuccess", False):
            skipped.append(pos_no)
            if tick:
                tick(0)
            continue
        for turn in range(turns):
            # heading 0 is the teleport's own view; then turns-1 turns of 360/turns degrees cover the circle
            # (saving the teleport's frame spares one render per position over turning a full 12 times)
            mev = tele if turn == 0 else backend.step(action="RotateRight", degrees=step_deg, agentId=MOVING)
            ev = mev.events[MOVING]
            if ev.instance_masks is None:
                raise BackendError(
                    "the backend returns no instance masks; collection needs them (AI2-THOR: renderInstanceSegmentation)"
                )
            frame = ev.frame
            if frame.shape != (size, size, 3):
                raise BackendError(f"the backend rendered {frame.shape} frames, collection asked for {size}x{size}")
            frames[len(metas)] = frame
            if objects is None:
                objects = scene_objects(ev.metadata)
            metas.append(
                {
                    "key": f"{plan.scene}/p{pos_no:05d}/t{turn:02d}",
                    "position": pos_no,
                    "turn": turn,
                    # the static agent's pose is the one it was placed at: reading its event's metadata would
                    # make the backend render its view too (events are lazy), for nothing
                    "agents": [pose_of(ev.metadata), static_pose],
                    "moving": MOVING,
                    **frame_labels(ev),
                }
            )
        if tick:
            tick(turns)
    extra = {"objects": objects or [], "static_agent": static_pose, "skipped_positions": skipped, "turns": turns}
    return frames[: len(metas)], metas, extra
