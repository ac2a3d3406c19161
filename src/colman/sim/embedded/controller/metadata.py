"""The ``metadata["objects"]`` entries of the embedded simulator, made once and shared.

An object's entry depends only on the object, on the agent's position (its ``distance``) and on whether it is
``visible``. So entries are made per (position, visibility distance): every object's entry as not visible,
and (when first needed) as visible; a list for an event is a choice between the two per object.

The objects that do not move are the same in every episode of a scene (an episode removes and places only
the TV), so their entries live in a :class:`StaticEntries` that the object tables of one static layout share:
a new episode copies only the moving objects' entries, not the sixty-odd others, at each position it visits.
Entries are handed out shared: treat them as read-only, as AI2-THOR's own metadata is meant to be. An object
table's entries at one position are :func:`~colman.sim.embedded.controller.table.entries_at`.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from colman.sim.embedded.rooms.scene import SceneObject

MOVING_TYPES = frozenset({"Television"})  # drawn over the cache: the task removes and places TVs every episode

#: Positions whose entries a table (or a static layout) keeps; beyond it they are made again each time.
MAX_POSITIONS = 8192


@functools.lru_cache(maxsize=8192)
def meta_base(o: SceneObject) -> dict[str, Any]:
    """An object's metadata without ``visible``/``distance``, made once per object (objects are immutable).

    It is never handed out itself: entries are ``{**base, "visible": ..., "distance": ...}`` copies, so only
    its nested dicts (position, bounding box) are shared, as they already were between events.
    """
    b = o.box
    cx, cy, cz = o.center
    corners = [[x, y, z] for x in (b[3], b[0]) for y in (b[4], b[1]) for z in (b[5], b[2])]
    return {
        "objectId": o.object_id,
        "objectType": o.object_type,
        "name": o.object_id.split("|")[0] + "_" + o.object_id.split("|", 1)[-1].replace("|", "_"),
        "position": {"x": cx, "y": cy, "z": cz},
        "rotation": {"x": 0.0, "y": o.rotation, "z": 0.0},
        "axisAlignedBoundingBox": {
            "center": {"x": cx, "y": cy, "z": cz},
            "size": {"x": b[3] - b[0], "y": b[4] - b[1], "z": b[5] - b[2]},
            "cornerPoints": corners,
        },
        "parentReceptacles": [o.parent] if o.parent else [],
        "pickupable": False,
        "moveable": o.object_type in MOVING_TYPES,
    }


class StaticEntries:
    """Per position: the static objects' entries as not visible and as visible (filled as needed)."""

    def __init__(self, objects: tuple[SceneObject, ...]) -> None:
        self.objects = objects  # the static objects, in table order: what tables must have to share this
        self.by_pos: dict[tuple, tuple[list[dict], list[dict | None]]] = {}
