"""The 30 embedded living rooms FloorPlan201-FloorPlan230 by name, and the generator that builds each one.

:func:`build_scene` builds a room in the order a person would: the shell (floor, door, windows;
:mod:`colman.sim.embedded.rooms.layout`), then the furniture and the decor
(:mod:`colman.sim.embedded.rooms.furnishing`). It is seeded from the scene *name* (SHA-256, never Python's
``hash()``), so the same name gives the same room on every machine and in every process; :func:`load_scene`
builds it on first use and keeps it.
"""

from __future__ import annotations

import functools
import re

from colman.errors import ConfigError
from colman.sim.embedded.rooms.furnishing import decorate, furnish
from colman.sim.embedded.rooms.layout import RoomBuilder
from colman.sim.embedded.rooms.scene import Scene

#: The embedded scenes, in order (the FurnLift living rooms).
SCENE_NAMES: tuple[str, ...] = tuple(f"FloorPlan{i}" for i in range(201, 231))

_NAME_RE = re.compile(r"^floorplan(\d+)(?:_physics)?$", flags=re.IGNORECASE)


def canonical_scene_name(name: str) -> str:
    """``FloorPlan201`` for ``FloorPlan201`` / ``floorplan201`` / ``FloorPlan201_physics``; ConfigError otherwise."""
    m = _NAME_RE.match(str(name).strip())
    canon = f"FloorPlan{int(m.group(1))}" if m else None
    if canon not in SCENE_NAMES:
        raise ConfigError(
            f"unknown embedded scene {name!r}; valid scenes are FloorPlan201 ... FloorPlan230 "
            f"({', '.join(SCENE_NAMES)})"
        )
    return canon


@functools.lru_cache(maxsize=64)
def load_scene(name: str) -> Scene:
    """The embedded living room of that name (built on first use, then cached; always the same room)."""
    return build_scene(canonical_scene_name(name))


def build_scene(name: str) -> Scene:
    """Build the living room ``name`` (a canonical name such as FloorPlan201)."""
    b = RoomBuilder(name)
    b.add_floor()
    b.add_door()
    b.add_windows()
    furnish(b)
    decorate(b)
    return b.scene()
