"""What a top-down map needs from the simulator beyond event metadata: a room's walls, floor outline and door, and
the colours the embedded renderer draws agents and object classes with.

This is the sim package's public face for maps (``colman.evaluation.topdown``, ``recording``, ``scene_show``), so
nothing outside ``colman.sim`` reads the embedded simulator's internals. Only the embedded simulator can answer
:func:`room_geometry`: AI2-THOR 5.0's metadata describes objects and reachable positions but not the walls of an
iTHOR scene, so for any other backend it returns None and a map is drawn from the metadata alone (the outline of
the reachable cells stands in for the walls; docs/recordings.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from colman.sim.embedded.rendering.shading import AGENT_COLOURS, CLASS_STYLE
from colman.sim.embedded.rooms.catalogue import canonical_scene_name, load_scene

#: The backend whose room geometry colman has (``--backend`` value).
GEOMETRY_BACKEND = "embedded"

Rect = tuple[float, float, float, float]  # x0, z0, x1, z1 (metres)


@dataclass(frozen=True)
class RoomGeometry:
    """A room's fixed structure seen from above, in world metres (AI2-THOR axes: x right, z forward)."""

    name: str
    outline: tuple[tuple[float, float], ...]  # the floor polygon, counter-clockwise seen from above
    walls: np.ndarray  # (N, 4) wall segments (xa, za, xb, zb) along the outline
    doors: tuple[Rect, ...]  # each door's footprint


def scene_name(backend: str, scene: str) -> str:
    """The canonical name of ``scene`` on ``backend``; a one-line ConfigError for an unknown embedded room.

    Other backends check their scene names when they load them, so the name is returned as given.
    """
    return canonical_scene_name(scene) if backend == GEOMETRY_BACKEND else scene


def room_geometry(backend: str, scene: str) -> RoomGeometry | None:
    """The walls, outline and doors of ``scene`` on ``backend``; None where the backend cannot tell (AI2-THOR)."""
    if backend != GEOMETRY_BACKEND:
        return None
    s = load_scene(scene)
    doors = tuple((b[0], b[2], b[3], b[5]) for b in s.structure)
    return RoomGeometry(s.name, tuple(s.outline), s.walls, doors)


def _rgb(colour: tuple[float, float, float]) -> tuple[int, int, int]:
    return (int(round(colour[0] * 255)), int(round(colour[1] * 255)), int(round(colour[2] * 255)))


def agent_rgb(i: int) -> tuple[int, int, int]:
    """The colour of agent ``i``'s body in the embedded renderer's views (8-bit RGB)."""
    return _rgb(AGENT_COLOURS[i % len(AGENT_COLOURS)])


def class_rgb(object_type: str) -> tuple[int, int, int] | None:
    """An object class's colour in the embedded renderer (8-bit RGB); None for a class it does not draw."""
    style = CLASS_STYLE.get(object_type)
    return _rgb(style[0]) if style else None
