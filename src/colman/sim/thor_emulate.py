"""The three actions of Cordial Sync's custom 2020 AI2-THOR build, on stock AI2-THOR 5.

Cordial Sync's FurnLift sampler relied on ``DisableAllObjectsOfType``, ``RandomlyCreateAndPlaceObjectOnFloor`` and
``GetPositionsObjectVisibleFrom`` (read in Cordial Sync's code). Stock builds may lack them, so at start the
backend probes which actions the build has (:func:`probe_actions`) and each protocol action uses, in order:

``DisableAllObjectsOfType``
    the build's own action; else ``DisableObject`` on every object of that type (``RemoveFromScene`` if the build
    lacks DisableObject). Either way the objects are left out of colman's metadata from then on.
``CreateObjectOnFloor`` (colman's name)
    the build's ``RandomlyCreateAndPlaceObjectOnFloor`` (random spot only); else colman moves an object of that type
    the scene already has (re-enabled if it was disabled): ``TeleportObject`` to shuffled reachable floor spots away
    from the agents and the four right-angle turns, keeping the first placement AI2-THOR accepts without collision.
    The object keeps its objectId; a scene without such an object cannot get one (stock AI2-THOR 5 has no spawning
    action colman can rely on).
``GetPositionsObjectVisibleFrom``
    the build's own action; else stock ``GetInteractablePoses`` (poses from which the object is within
    visibilityDistance and in view); else teleporting the agent through every reachable position near the object
    and every turn, reading ``visible`` from the metadata, and teleporting it back.
"""

from __future__ import annotations

import math
import random
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from colman.sim.thor import ThorBackend

#: Actions a build may or may not have; the backend probes each once at start.
PROBED_ACTIONS = (
    "DisableAllObjectsOfType",
    "RandomlyCreateAndPlaceObjectOnFloor",
    "GetPositionsObjectVisibleFrom",
    "GetInteractablePoses",
    "DisableObject",
    "EnableObject",
    "RemoveFromScene",
    "Pass",
)
#: Arguments that make each probe harmless: no object of this type or id exists.
_PROBE_TYPE = "ColmanProbeNoSuchType"
_PROBE_ID = "ColmanProbe|0|0|0"

Result = tuple[Any, bool, str, Any]  # (raw ai2thor event, success, error message, actionReturn)


def is_invalid_action(metadata: dict[str, Any]) -> bool:
    """True when Unity answered that it has no such action (errorCode ``InvalidAction``, "Invalid action: X")."""
    return metadata.get("errorCode") == "InvalidAction" or str(metadata.get("errorMessage", "")).startswith(
        "Invalid action"
    )


def probe_actions(backend: ThorBackend) -> frozenset[str]:
    """Which of :data:`PROBED_ACTIONS` the build has: anything but an InvalidAction answer means it exists."""
    present = set()
    for action in PROBED_ACTIONS:
        args: dict[str, Any] = {}
        if action in ("DisableAllObjectsOfType", "RandomlyCreateAndPlaceObjectOnFloor"):
            args = {"objectType": _PROBE_TYPE}
        elif action != "Pass":
            args = {"objectId": _PROBE_ID}
        event = backend.raw_step(action, agentId=0, **args)
        if not is_invalid_action(event.metadata):
            present.add(action)
    return frozenset(present)


def _objects(event: Any) -> list[dict[str, Any]]:
    return list(event.metadata.get("objects") or [])


def _agents(event: Any) -> list[dict[str, Any]]:
    return [e.metadata["agent"] for e in (getattr(event, "events", None) or [event])]


def disable_all_objects_of_type(backend: ThorBackend, objectType: str, **kwargs: Any) -> Result:  # noqa: N803
    before = [o for o in _objects(backend.raw_last_event) if o.get("objectType") == objectType]
    ids = [o["objectId"] for o in before]
    if "DisableAllObjectsOfType" in backend.capabilities:
        event = backend.raw_step("DisableAllObjectsOfType", objectType=objectType, **kwargs)
        ok = bool(event.metadata.get("lastActionSuccess"))
        if ok:
            backend.hide(ids, objectType)
        return event, ok, str(event.metadata.get("errorMessage", "")), ids
    single = "DisableObject" if "DisableObject" in backend.capabilities else "RemoveFromScene"
    event, errors = backend.raw_last_event, []
    for object_id in ids:
        event = backend.raw_step(single, objectId=object_id, **kwargs)
        if event.metadata.get("lastActionSuccess"):
            backend.hide([object_id], objectType, removed=single == "RemoveFromScene")
        else:
            errors.append(f"{single} {object_id}: {event.metadata.get('errorMessage', '')}")
    return event, not errors, "; ".join(errors), ids


def _floor_y(objects: list[dict[str, Any]]) -> float:
    """Top of the scene's Floor object (iTHOR scenes have one), else 0 (iTHOR floors lie at y = 0)."""
    for o in objects:
        if o.get("objectType") == "Floor" and o.get("axisAlignedBoundingBox"):
            box = o["axisAlignedBoundingBox"]
            return float(box["center"]["y"]) + float(box["size"]["y"]) / 2
    return 0.0


def _half_height(obj: dict[str, Any]) -> float:
    box = obj.get("axisAlignedBoundingBox") or {}
    center_y = float((box.get("center") or obj["position"])["y"])
    size_y = float((box.get("size") or {"y": 0.0})["y"])
    return float(obj["position"]["y"]) - (center_y - size_y / 2)  # pivot height above the bottom face


def _far_from_agents(p: dict[str, float], agents: list[dict[str, Any]], clearance: float) -> bool:
    return all(abs(p["x"] - a["position"]["x"]) + abs(p["z"] - a["position"]["z"]) > clearance - 1e-6 for a in agents)


def create_object_on_floor(
    backend: ThorBackend,
    objectType: str,  # noqa: N803
    position: dict[str, float] | None = None,
    rotation: dict[str, float] | float | None = None,
    **kwargs: Any,
) -> Result:
    rng: random.Random = backend.rng
    if position is None and "RandomlyCreateAndPlaceObjectOnFloor" in backend.capabilities:
        known = {o["objectId"] for o in _objects(backend.raw_last_event)}
        event = backend.raw_step("RandomlyCreateAndPlaceObjectOnFloor", objectType=objectType, **kwargs)
        ok = bool(event.metadata.get("lastActionSuccess"))
        new_id = event.metadata.get("actionReturn")
        if ok and not isinstance(new_id, str):
            fresh = [o["objectId"] for o in _objects(event) if o.get("objectType") == objectType]
            fresh = [i for i in fresh if i not in known] or fresh
            new_id = fresh[0] if fresh else None
        if ok:
            backend.unhide([new_id])
        return event, ok and new_id is not None, str(event.metadata.get("errorMessage", "")), new_id

    agent_id = int(kwargs.pop("agentId", 0))
    candidates = backend.hidden_of_type(objectType) + [
        o["objectId"] for o in _objects(backend.raw_last_event) if o.get("objectType") == objectType
    ]
    if not candidates:
        return backend.raw_last_event, False, f"no {objectType} in this scene to place on the floor", None
    object_id = candidates[0]
    if backend.is_disabled(object_id):
        if "EnableObject" not in backend.capabilities:
            return backend.raw_last_event, False, f"{object_id} was removed and this build has no EnableObject", None
        event = backend.raw_step("EnableObject", objectId=object_id, agentId=agent_id)
        if not event.metadata.get("lastActionSuccess"):
            return event, False, f"EnableObject {object_id}: {event.metadata.get('errorMessage', '')}", None
    backend.unhide([object_id])
    current = backend.raw_last_event
    obj = next((o for o in _objects(current) if o["objectId"] == object_id), None)
    if obj is None:
        return current, False, f"{object_id} is not in the scene metadata", None
    floor = _floor_y(_objects(current))
    lift = _half_height(obj)
    if position is not None:
        spots = [{"x": float(position["x"]), "z": float(position["z"])}]
    else:
        reach = backend.raw_step("GetReachablePositions", agentId=agent_id).metadata.get("actionReturn") or []
        agents = _agents(backend.raw_last_event)
        spots = [p for p in reach if _far_from_agents(p, agents, 2 * backend.cfg.grid_size)]
        rng.shuffle(spots)
        spots = spots[:60]  # bounded work; Cordial Sync's sampler also gives up and resamples the episode
    if rotation is None:
        turns = [0.0, 90.0, 180.0, 270.0]
        rng.shuffle(turns)
    else:
        turns = [float(rotation["y"] if isinstance(rotation, dict) else rotation)]
    last_error = "no free floor spot accepted the object"
    for spot in spots:
        for turn in turns:
            target = {"x": spot["x"], "y": floor + lift + 0.01, "z": spot["z"]}
            event = backend.raw_step(
                "TeleportObject",
                objectId=object_id,
                position=target,
                rotation={"x": 0.0, "y": turn, "z": 0.0},
                forceAction=False,
                forceKinematic=True,
                agentId=agent_id,
            )
            if event.metadata.get("lastActionSuccess"):
                return event, True, "", object_id
            last_error = str(event.metadata.get("errorMessage", last_error))
    return backend.raw_last_event, False, f"could not place {object_id} on the floor: {last_error}", None


def _pose(p: dict[str, Any], rotation: float, horizon: float) -> dict[str, float]:
    return {"x": float(p["x"]), "y": float(p["y"]), "z": float(p["z"]), "rotation": rotation, "horizon": horizon}


def _box_distance(p: dict[str, float], obj: dict[str, Any]) -> float:
    """Horizontal distance from a point to the object's bounding box (0 inside it)."""
    box = obj.get("axisAlignedBoundingBox") or {}
    c = box.get("center") or obj["position"]
    s = box.get("size") or {"x": 0.0, "z": 0.0}
    dx = max(abs(p["x"] - float(c["x"])) - float(s["x"]) / 2, 0.0)
    dz = max(abs(p["z"] - float(c["z"])) - float(s["z"]) / 2, 0.0)
    return math.hypot(dx, dz)


def get_positions_object_visible_from(backend: ThorBackend, objectId: str, **kwargs: Any) -> Result:  # noqa: N803
    cfg = backend.cfg
    agent_id = int(kwargs.pop("agentId", 0))
    turns = [float(r) for r in range(0, 360, cfg.rotate_step)]
    horizon = float(kwargs.pop("horizon", cfg.horizon))
    if "GetPositionsObjectVisibleFrom" in backend.capabilities:
        event = backend.raw_step("GetPositionsObjectVisibleFrom", objectId=objectId, agentId=agent_id, **kwargs)
        ok = bool(event.metadata.get("lastActionSuccess"))
        return event, ok, str(event.metadata.get("errorMessage", "")), event.metadata.get("actionReturn") or []
    if "GetInteractablePoses" in backend.capabilities:
        event = backend.raw_step(
            "GetInteractablePoses",
            objectId=objectId,
            rotations=turns,
            horizons=[horizon],
            standings=[True],
            agentId=agent_id,
        )
        ok = bool(event.metadata.get("lastActionSuccess"))
        poses = [_pose(p, float(p["rotation"]), float(p["horizon"])) for p in event.metadata.get("actionReturn") or []]
        return event, ok, str(event.metadata.get("errorMessage", "")), poses
    # colman fallback: walk the agent through the candidate poses and ask AI2-THOR what it sees from each.
    start = backend.raw_last_event
    obj = next((o for o in _objects(start) if o["objectId"] == objectId), None)
    if obj is None:
        return start, False, f"no object {objectId} in the scene", []
    home = _agents(start)[agent_id]
    reach = backend.raw_step("GetReachablePositions", agentId=agent_id).metadata.get("actionReturn") or []
    near = [p for p in reach if _box_distance(p, obj) <= cfg.visibility_distance + cfg.grid_size]
    poses = []
    for p in near:
        for turn in turns:
            event = backend.raw_step(
                "TeleportFull",
                position={"x": p["x"], "y": p["y"], "z": p["z"]},
                rotation={"x": 0.0, "y": turn, "z": 0.0},
                horizon=horizon,
                standing=True,
                agentId=agent_id,
            )
            if not event.metadata.get("lastActionSuccess"):
                break  # the spot is blocked (e.g. by the other agent): no turn will do
            seen = next((o for o in _objects(event) if o["objectId"] == objectId), None)
            if seen is not None and seen.get("visible"):
                poses.append(_pose(p, turn, horizon))
    event = backend.raw_step(
        "TeleportFull",
        position=dict(home["position"]),
        rotation=dict(home["rotation"]),
        horizon=float(home.get("cameraHorizon", horizon)),
        standing=bool(home.get("isStanding", True)),
        forceAction=True,
        agentId=agent_id,
    )
    restored = bool(event.metadata.get("lastActionSuccess"))
    return event, restored, "" if restored else "could not put the agent back where it stood", poses


EMULATED = {
    "DisableAllObjectsOfType": disable_all_objects_of_type,
    "CreateObjectOnFloor": create_object_on_floor,
    "GetPositionsObjectVisibleFrom": get_positions_object_visible_from,
}
