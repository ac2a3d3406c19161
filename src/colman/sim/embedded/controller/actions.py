"""Object actions of the embedded controller and the argument checks shared by all actions.

``DisableAllObjectsOfType`` / ``DisableObject`` remove objects (the first also what stands on them); ``CreateObjectOnFloor`` places an object of
a type (shaped like the last one of that type the room had, e.g. the scene's own TV) at a given or random
free floor spot; ``TeleportObject`` moves an object (the TV is lifted this way); and
``GetPositionsObjectVisibleFrom`` lists the poses from which an object is visible by the same rule as
``metadata["objects"][i]["visible"]`` (pixels in the frame, within ``visibilityDistance``), other agents
ignored.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from colman.classes import CLASSES
from colman.sim.embedded.controller.state import ControllerState
from colman.sim.embedded.controller.table import MAX_AGENTS, OBJ_BASE, ObjectTable
from colman.sim.embedded.controller.visibility import visible_poses
from colman.sim.embedded.geometry import (
    AGENT_RADIUS,
    local_to_world,
    rect_inside,
    rects_overlap,
    union_box,
)
from colman.sim.embedded.rng import StableRandom
from colman.sim.embedded.rooms.furniture import SMALL_SIZES
from colman.sim.embedded.rooms.scene import SceneObject, make_object_id


class ActionFailed(Exception):
    """An action did not succeed; the message becomes ``errorMessage``."""


def number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ActionFailed(f"argument {name} must be a finite number, got {value!r}")
    return float(value)


def xyz(name: str, value: Any, need_y: bool = False) -> tuple[float, float, float]:
    if not isinstance(value, Mapping) or "x" not in value or "z" not in value or (need_y and "y" not in value):
        raise ActionFailed(f"argument {name} must be a dict with x{', y' if need_y else ''} and z, got {value!r}")
    return number(f"{name}.x", value["x"]), number(f"{name}.y", value.get("y", 0.0)), number(f"{name}.z", value["z"])


def yaw(name: str, value: Any) -> float:
    if isinstance(value, Mapping):
        value = value.get("y", 0.0)
    return number(name, value)


# ---- helpers ------------------------------------------------------------------------------------------------
def _new_table(c: ControllerState, present: list[int], moving: frozenset[int]) -> None:
    c.set_table(ObjectTable(c.scene, c.registry, present, moving))  # type: ignore[arg-type]


def _object_index(c: ControllerState, object_id: Any) -> int:
    if not isinstance(object_id, str):
        raise ActionFailed(f"argument objectId must be an object id string, got {object_id!r}")
    i = c.table.index(object_id)
    if i is None:
        raise ActionFailed(f"object {object_id} is not in the scene")
    return c.table.present[i]


def _template(c: ControllerState, object_type: str) -> list[tuple[float, ...]]:
    """Local-frame boxes (front +z, on y = 0) of the scene's own object of this type (its last one), or else of the
    first one created since the reset, or else a class box.

    Always taken from the same object, so a TV placed after a thousand others has the shape of the first: a
    template taken from the last placed copy would drift by the rounding of every placement before it.
    """
    own = [o for o in c.scene.objects if o.object_type == object_type]  # type: ignore[union-attr]
    created = (o for o in c.registry[len(c.scene.objects) :] if o.object_type == object_type)  # type: ignore[union-attr]
    o = own[-1] if own else next(created, None)
    if o is not None:
        b = o.box
        cx, cz = (b[0] + b[3]) / 2, (b[2] + b[5]) / 2
        inv = (-o.rotation) % 360.0
        return [local_to_world((p[0] - cx, p[1] - b[1], p[2] - cz, p[3] - cx, p[4] - b[1], p[5] - cz), 0, 0, inv)
                for p in o.parts]  # fmt: skip
    w, d, h = SMALL_SIZES.get(object_type, (0.5, 0.5, 0.5))
    return [(-w / 2, 0.0, -d / 2, w / 2, h, d / 2)]


def _agents_clear(c: ControllerState, fp: tuple[float, float, float, float], margin: float) -> bool:
    for p in c.poses:
        dx = max(fp[0] - p.x, 0.0, p.x - fp[2])
        dz = max(fp[1] - p.z, 0.0, p.z - fp[3])
        if math.hypot(dx, dz) < margin:
            return False
    return True


# ---- actions ------------------------------------------------------------------------------------------------
def disable_type(c: ControllerState, agent: int, objectType: Any = None) -> None:
    if objectType not in CLASSES:
        raise ActionFailed(f"argument objectType must be one of the 50 classes, got {objectType!r}")
    gone = {c.registry[k].object_id for k in c.table.present if c.registry[k].object_type == objectType}
    # what stood on a removed object goes with it (an armchair's pillows, a side table's lamp), not left in the air
    grew = True
    while grew:
        more = {c.registry[k].object_id for k in c.table.present if c.registry[k].parent in gone}
        grew = not more <= gone
        gone |= more
    keep = [k for k in c.table.present if c.registry[k].object_id not in gone]
    if len(keep) != len(c.table.present):
        _new_table(c, keep, c.table.moving)


def disable_object(c: ControllerState, agent: int, objectId: Any = None) -> None:
    k = _object_index(c, objectId)
    _new_table(c, [j for j in c.table.present if j != k], c.table.moving)


def create_on_floor(c: ControllerState, agent: int, objectType: Any = None, position: Any = None,
                    rotation: Any = None, seed: Any = None, forceAction: bool = False) -> str:  # fmt: skip
    """Place a new object on the floor; returns its objectId."""
    if objectType not in CLASSES or objectType == "Floor":
        raise ActionFailed(f"argument objectType must be one of the 50 classes (not Floor), got {objectType!r}")
    if len(c.registry) + OBJ_BASE >= 32000:
        raise ActionFailed("too many objects created in this scene; reset it")
    rng = c.rng if seed is None else StableRandom(int(number("seed", seed)))
    local = _template(c, objectType)
    scene = c.scene
    rects = [tuple(r) for r in scene.floor_rects]  # type: ignore[union-attr]

    taken = {o.object_id for o in c.registry}  # the registry does not change while candidates are tried

    def candidate(x: float, z: float, yw: float) -> SceneObject | None:
        parts = [local_to_world(p, x, z, yw) for p in local]  # type: ignore[arg-type]
        b = union_box(parts)
        fp = (b[0], b[2], b[3], b[5])
        if not any(rect_inside(fp, r, 0.02) for r in rects):
            return None
        if not forceAction:
            if any(rects_overlap(fp, tuple(o), 0.02) for o in c.table.obstacles):
                return None
            if not _agents_clear(c, fp, AGENT_RADIUS):
                return None
        oid = make_object_id(objectType, ((b[0] + b[3]) / 2, (b[1] + b[4]) / 2, (b[2] + b[5]) / 2))
        k = 2
        base = oid
        while oid in taken:
            oid, k = f"{base}|{k}", k + 1
        return SceneObject(oid, objectType, tuple(parts), yw, True, None, 1.0)

    obj = None
    if position is not None:
        x, _, z = xyz("position", position)
        yw = rng.choice((0.0, 90.0, 180.0, 270.0)) if rotation is None else yaw("rotation", rotation) % 360.0
        obj = candidate(x, z, yw)
        if obj is None:
            raise ActionFailed(f"cannot place {objectType} at ({x:.2f}, {z:.2f}): not free floor")
    else:
        cells = c.reachable_cells()
        for _ in range(60):
            i, j = rng.choice(cells)
            yw = rng.choice((0.0, 90.0, 180.0, 270.0)) if rotation is None else yaw("rotation", rotation) % 360.0
            obj = candidate(i * c.grid, j * c.grid, yw)
            if obj is None:
                continue
            obs = np.vstack([c.table.obstacles, np.asarray([obj.footprint])])
            area, _ = c.free_area(obs)
            poses_ok = all((round(p.x / c.grid), round(p.z / c.grid)) in area for p in c.poses) if area else False
            if area and len(area) >= 0.9 * (len(c.reachable_cells()) - 12) and poses_ok:
                break
            obj = None
        if obj is None:
            raise ActionFailed(f"found no free floor spot for a {objectType}")
    c.registry.append(obj)
    k = len(c.registry) - 1
    _new_table(c, [*c.table.present, k], c.table.moving | {k})
    return obj.object_id


def teleport_object(c: ControllerState, agent: int, objectId: Any = None, position: Any = None,
                    rotation: Any = None, forceAction: bool = True) -> None:  # fmt: skip
    """Move an object so that its bounding-box centre is at ``position`` (the TV is lifted this way)."""
    k = _object_index(c, objectId)
    if position is None:
        raise ActionFailed("TeleportObject needs position={x, y, z}")
    x, y, z = xyz("position", position, need_y=True)
    o = c.registry[k]
    cx, cy, cz = o.center
    moved = o.moved(x - cx, y - cy, z - cz)
    b = moved.box
    fp = (b[0], b[2], b[3], b[5])
    if not any(rect_inside(fp, tuple(r), 0.0) for r in c.scene.floor_rects) or b[1] < -1e-6 or \
            b[4] > c.scene.wall_height + 1e-6:  # type: ignore[union-attr]  # fmt: skip
        raise ActionFailed(f"cannot teleport {objectId} there: outside the room")
    if not forceAction and b[1] < 1.62 and not _agents_clear(c, fp, 0.12):
        raise ActionFailed(f"cannot teleport {objectId} there: an agent is in the way")
    c.registry[k] = moved
    _new_table(c, list(c.table.present), c.table.moving | {k})


def visible_from(c: ControllerState, agent: int, objectId: Any = None, horizons: Any = None) -> list[dict]:
    """Poses (reachable position x rotation in rotateStepDegrees steps x horizon) from which the object is visible
    (:mod:`colman.sim.embedded.controller.visibility`)."""
    i = c.table.index(objectId) if isinstance(objectId, str) else None
    if i is None:
        raise ActionFailed(f"object {objectId!r} is not in the scene")
    hs = [c.poses[agent].horizon] if horizons is None else [number("horizons", h) for h in horizons]
    return visible_poses(c, i, hs)


OBJECT_ACTIONS: dict[str, tuple[Any, tuple[str, ...]]] = {
    "DisableAllObjectsOfType": (disable_type, ("objectType",)),
    "DisableObject": (disable_object, ("objectId",)),
    "RemoveFromScene": (disable_object, ("objectId",)),
    "CreateObjectOnFloor": (create_on_floor, ("objectType", "position", "rotation", "seed", "forceAction")),
    "TeleportObject": (teleport_object, ("objectId", "position", "rotation", "forceAction")),
    "GetPositionsObjectVisibleFrom": (visible_from, ("objectId", "horizons")),
}

assert MAX_AGENTS >= 1
