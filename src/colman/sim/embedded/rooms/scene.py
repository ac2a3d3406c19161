"""A living room as data: :class:`Scene`, its objects (:class:`SceneObject`), and their JSON round trip.

A :class:`Scene` is plain data: the floor outline (one rectangle, or two overlapping ones for an L-shaped
room), the wall height, structural boxes (the door), and the objects, each a union of axis-aligned boxes
with an AI2-THOR object type from :data:`colman.classes.CLASSES`. The 30 rooms by name, and the procedural
generator that makes them, are :mod:`colman.sim.embedded.rooms.catalogue`.

Object ids follow AI2-THOR's ``Type|+x.xx|+y.yy|+z.zz`` form (the centre of the object's bounding box when
the scene was built, two decimals); an object keeps its id when it is moved.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from colman.classes import CLASSES
from colman.errors import DataError
from colman.sim.embedded.geometry import Box, Rect, footprint, outline_segments, union_box

#: Object types whose instances are wall decor: thin, mounted on a wall, never in an agent's way.
WALL_DECOR = frozenset({"Painting", "Mirror", "Window", "Curtains", "Blinds", "LightSwitch"})

SCENE_FORMAT = "colman-embedded-scene/1"


def make_object_id(object_type: str, center: tuple[float, float, float]) -> str:
    """AI2-THOR style id: ``Television|+01.25|+00.80|-02.00``."""
    x, y, z = center
    return f"{object_type}|{x:+06.2f}|{y:+06.2f}|{z:+06.2f}"


@dataclass(frozen=True)
class SceneObject:
    """One object: a union of axis-aligned boxes (world coordinates, metres) of one AI2-THOR type."""

    object_id: str
    object_type: str
    parts: tuple[Box, ...]
    rotation: float = 0.0  # yaw the object faces, degrees (0, 90, 180, 270)
    obstacle: bool = True  # its footprint blocks agents
    parent: str | None = None  # the object it stands on (a receptacle), if any
    tint: float = 1.0  # per-instance brightness variation of the class colour

    def __post_init__(self) -> None:
        if self.object_type not in CLASSES:
            raise DataError(f"object {self.object_id!r} has type {self.object_type!r}, not one of the 50 classes")
        if not self.parts:
            raise DataError(f"object {self.object_id!r} has no geometry")

    @functools.cached_property
    def box(self) -> Box:
        """Axis-aligned bounding box (x0, y0, z0, x1, y1, z1) of all parts (computed once: objects are immutable)."""
        return union_box(self.parts) if len(self.parts) > 1 else self.parts[0]

    @property
    def center(self) -> tuple[float, float, float]:
        b = self.box
        return ((b[0] + b[3]) / 2, (b[1] + b[4]) / 2, (b[2] + b[5]) / 2)

    @property
    def size(self) -> tuple[float, float, float]:
        b = self.box
        return (b[3] - b[0], b[4] - b[1], b[5] - b[2])

    @property
    def footprint(self) -> Rect:
        """The x/z box the object covers on the floor (what a top-down map draws)."""
        return footprint(self.box)

    def moved(self, dx: float, dy: float, dz: float, *, object_id: str | None = None) -> SceneObject:
        """The same object shifted by (dx, dy, dz)."""
        parts = tuple((b[0] + dx, b[1] + dy, b[2] + dz, b[3] + dx, b[4] + dy, b[5] + dz) for b in self.parts)
        return SceneObject(object_id or self.object_id, self.object_type, parts, self.rotation, self.obstacle,
                           self.parent, self.tint)  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        return {
            "objectId": self.object_id,
            "objectType": self.object_type,
            "parts": [list(p) for p in self.parts],
            "rotation": self.rotation,
            "obstacle": self.obstacle,
            "parent": self.parent,
            "tint": self.tint,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SceneObject:
        return cls(
            object_id=str(d["objectId"]),
            object_type=str(d["objectType"]),
            parts=tuple(tuple(float(v) for v in p) for p in d["parts"]),  # type: ignore[misc]
            rotation=float(d.get("rotation", 0.0)),
            obstacle=bool(d.get("obstacle", True)),
            parent=d.get("parent"),
            tint=float(d.get("tint", 1.0)),
        )


@dataclass(frozen=True)
class Scene:
    """A living room: outline, walls, structure (the door) and objects. Treat it as read-only data."""

    name: str
    floor_rects: tuple[Rect, ...]  # overlapping rectangles whose union is the floor
    outline: tuple[tuple[float, float], ...]  # the floor polygon, counter-clockwise seen from above
    wall_height: float
    objects: tuple[SceneObject, ...]
    structure: tuple[Box, ...] = ()  # the door (not an object class)
    style: dict[str, Any] = field(default_factory=dict)  # floor / wall colours and patterns

    @property
    def walls(self) -> np.ndarray:
        """Wall segments (N, 4) = (xa, za, xb, zb) along the outline."""
        return outline_segments(self.outline)

    @property
    def bounds(self) -> Rect:
        r = np.asarray(self.floor_rects)
        return (float(r[:, 0].min()), float(r[:, 1].min()), float(r[:, 2].max()), float(r[:, 3].max()))

    def objects_of_type(self, object_type: str) -> list[SceneObject]:
        return [o for o in self.objects if o.object_type == object_type]

    @property
    def television(self) -> SceneObject:
        """The scene's own TV (every embedded living room has exactly one)."""
        tvs = self.objects_of_type("Television")
        if not tvs:
            raise DataError(f"scene {self.name} has no Television")
        return tvs[0]

    def get(self, object_id: str) -> SceneObject:
        for o in self.objects:
            if o.object_id == object_id:
                return o
        raise KeyError(object_id)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": SCENE_FORMAT,
            "name": self.name,
            "floorRects": [list(r) for r in self.floor_rects],
            "outline": [list(p) for p in self.outline],
            "wallHeight": self.wall_height,
            "structure": [list(b) for b in self.structure],
            "style": self.style,
            "objects": [o.to_dict() for o in self.objects],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Scene:
        if d.get("format") != SCENE_FORMAT:
            raise DataError(f"not an embedded scene (format {d.get('format')!r}, expected {SCENE_FORMAT!r})")
        try:
            return cls(
                name=str(d["name"]),
                floor_rects=tuple(tuple(float(v) for v in r) for r in d["floorRects"]),  # type: ignore[misc]
                outline=tuple((float(p[0]), float(p[1])) for p in d["outline"]),
                wall_height=float(d["wallHeight"]),
                objects=tuple(SceneObject.from_dict(o) for o in d["objects"]),
                structure=tuple(tuple(float(v) for v in b) for b in d.get("structure", [])),  # type: ignore[misc]
                style=dict(d.get("style", {})),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise DataError(f"embedded scene JSON is missing or has a bad field ({exc}); re-save it with "
                            "Scene.to_json()") from exc  # fmt: skip

    @classmethod
    def from_json(cls, text: str) -> Scene:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DataError(f"embedded scene JSON does not parse ({exc.msg} at line {exc.lineno})") from exc
        return cls.from_dict(data)
