"""Procedural living rooms: the room shell (outline, walls, door, windows) and the placement primitives.

:func:`~colman.sim.embedded.rooms.catalogue.build_scene` makes a room with them: it is seeded from the scene
name only, so a name always gives the same room. The furnishing rules (sofa facing the TV, coffee table
between, armchairs, lamps, plants, shelves, small objects on surfaces) are in
:mod:`colman.sim.embedded.rooms.furnishing`; this module provides the room and a :class:`RoomBuilder` that
accepts a placement only if it stays inside the floor, clear of other furniture and keep-out zones (the door,
the space in front of the TV), and leaves every free grid cell connected to every other one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from colman.sim.embedded.geometry import (
    Box,
    Rect,
    components,
    footprint,
    free_cells,
    local_to_world,
    outline_segments,
    rect_inside,
    rects_overlap,
    union_box,
)
from colman.sim.embedded.rng import StableRandom
from colman.sim.embedded.rooms.furniture import Recipe
from colman.sim.embedded.rooms.scene import WALL_DECOR, Scene, SceneObject, make_object_id

GRID = 0.25  # connectivity is checked on the default FurnLift grid

FLOOR_STYLES = {
    "planks": [(0.55, 0.38, 0.24), (0.66, 0.5, 0.33), (0.45, 0.3, 0.2), (0.72, 0.6, 0.45)],
    "tiles": [(0.78, 0.76, 0.72), (0.6, 0.58, 0.55), (0.7, 0.64, 0.56)],
    "carpet": [(0.5, 0.42, 0.36), (0.42, 0.45, 0.5), (0.56, 0.52, 0.44)],
}
WALL_COLOURS = [(0.88, 0.86, 0.8), (0.82, 0.85, 0.86), (0.9, 0.84, 0.74), (0.78, 0.82, 0.76), (0.86, 0.8, 0.8),
                (0.93, 0.92, 0.9)]  # fmt: skip


@dataclass
class Wall:
    """One wall segment from ``a`` to ``b`` with the inward normal ``n``; ``busy`` = used (s0, s1, y0, y1) spans."""

    a: tuple[float, float]
    b: tuple[float, float]
    n: tuple[float, float]
    busy: list[tuple[float, float, float, float]] = field(default_factory=list)

    @property
    def length(self) -> float:
        return math.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1])

    @property
    def dir(self) -> tuple[float, float]:
        L = self.length
        return ((self.b[0] - self.a[0]) / L, (self.b[1] - self.a[1]) / L)

    @property
    def yaw(self) -> float:
        """The yaw of something standing against this wall and facing into the room."""
        return math.degrees(math.atan2(self.n[0], self.n[1])) % 360.0

    def point(self, s: float, off: float) -> tuple[float, float]:
        """The point ``s`` metres along the wall and ``off`` metres into the room."""
        d = self.dir
        return (self.a[0] + d[0] * s + self.n[0] * off, self.a[1] + d[1] * s + self.n[1] * off)

    def free(self, s0: float, s1: float, y0: float, y1: float, margin: float = 0.1) -> bool:
        if s0 < margin or s1 > self.length - margin:
            return False
        return all(not (s0 < b1 + margin and b0 < s1 + margin and y0 < c1 and c0 < y1) for b0, b1, c0, c1 in self.busy)


def room_shape(rng: StableRandom) -> tuple[list[Rect], list[tuple[float, float]]]:
    """Floor rectangles and outline of a room 4-8 m a side; about a third are L-shaped."""
    W, D = rng.snapped(4.0, 8.0, 0.25), rng.snapped(4.0, 8.0, 0.25)
    if max(W, D) >= 5.5 and rng.chance(0.35):
        cw = rng.snapped(0.3 * W, min(0.45 * W, W - 2.75), 0.25)
        cd = rng.snapped(0.3 * D, min(0.45 * D, D - 2.75), 0.25)
        rects = [(0.0, 0.0, W, D - cd), (0.0, 0.0, W - cw, D)]
        outline = [(0.0, 0.0), (W, 0.0), (W, D - cd), (W - cw, D - cd), (W - cw, D), (0.0, D)]
        if rng.chance(0.5):  # mirror in x
            rects = [(W - r[2], r[1], W - r[0], r[3]) for r in rects]
            outline = [(W - x, z) for x, z in reversed(outline)]
        if rng.chance(0.5):  # mirror in z
            rects = [(r[0], D - r[3], r[2], D - r[1]) for r in rects]
            outline = [(x, D - z) for x, z in reversed(outline)]
    else:
        rects = [(0.0, 0.0, W, D)]
        outline = [(0.0, 0.0), (W, 0.0), (W, D), (0.0, D)]
    return rects, outline


class RoomBuilder:
    """Collects objects for one room; every ``place*`` call checks the rules and returns None when they fail."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.rng = StableRandom(f"colman-embedded-scene/{name}")
        rects, outline = room_shape(self.rng)
        self.floor_rects = rects
        self.outline = outline
        self.segments = outline_segments(outline)
        self.rects_arr = np.asarray(rects, dtype=float)
        self.wall_height = round(self.rng.uniform(2.6, 3.0), 2)
        self.walls = [self._wall(seg) for seg in self.segments]
        self.objects: list[SceneObject] = []
        self.obstacles: list[Rect] = []
        self.keepout: list[Rect] = []
        self.structure: list[Box] = []
        self.surfaces: list[tuple[SceneObject, Rect, float, float]] = []  # (owner, world rect, top y, headroom)
        self.placement: dict[str, tuple[Recipe, float, float, float, float]] = {}  # id -> recipe, cx, cz, yaw, y
        self.tall: list[tuple[Rect, float]] = []  # footprints with heights, to keep decor visible
        self.n_cells = len(free_cells(self.rects_arr, self.segments, np.zeros((0, 4)), GRID))

    def _wall(self, seg: np.ndarray) -> Wall:
        a, b = (float(seg[0]), float(seg[1])), (float(seg[2]), float(seg[3]))
        L = math.hypot(b[0] - a[0], b[1] - a[1])
        d = ((b[0] - a[0]) / L, (b[1] - a[1]) / L)
        for n in ((-d[1], d[0]), (d[1], -d[0])):
            mx, mz = (a[0] + b[0]) / 2 + n[0] * 0.05, (a[1] + b[1]) / 2 + n[1] * 0.05
            if any(r[0] < mx < r[2] and r[1] < mz < r[3] for r in self.floor_rects):
                return Wall(a, b, (round(n[0], 6) + 0.0, round(n[1], 6) + 0.0))
        raise AssertionError("wall with no inside")  # pragma: no cover - outlines are built to be valid

    # ---- checks ---------------------------------------------------------------------------------------------
    def inside(self, fp: Rect, margin: float = 0.0) -> bool:
        return any(rect_inside(fp, r, margin) for r in self.floor_rects)

    def connected_after(self, fp: Rect) -> bool:
        """True if adding this footprint leaves all free cells connected and at least half the room free."""
        obs = np.asarray([*self.obstacles, fp], dtype=float)
        cells = free_cells(self.rects_arr, self.segments, obs, GRID)
        if len(cells) < 0.45 * self.n_cells:
            return False
        return len(components(cells)) == 1

    def new_id(self, object_type: str, parts: list[Box]) -> str:
        b = union_box(parts)
        oid = make_object_id(object_type, ((b[0] + b[3]) / 2, (b[1] + b[4]) / 2, (b[2] + b[5]) / 2))
        taken = {o.object_id for o in self.objects}
        k = 2
        base = oid
        while oid in taken:
            oid, k = f"{base}|{k}", k + 1
        return oid

    # ---- placement ------------------------------------------------------------------------------------------
    def place(
        self,
        object_type: str,
        recipe: Recipe,
        cx: float,
        cz: float,
        yaw: float,
        *,
        base_y: float = 0.0,
        parent: SceneObject | None = None,
        obstacle: bool | None = None,
        keepout_ok: bool = False,
        gap: float = 0.04,
        check: bool = True,
    ) -> SceneObject | None:
        """Place a recipe at (cx, cz) turned to ``yaw``; None (nothing placed) if a rule fails."""
        parts = [local_to_world(p, cx, cz, yaw, base_y) for p in recipe.parts]
        fp = footprint(union_box(parts))
        is_obstacle = (object_type not in WALL_DECOR and parent is None) if obstacle is None else obstacle
        if check:
            if not self.inside(fp):
                return None
            if is_obstacle and any(rects_overlap(fp, o, gap) for o in self.obstacles):
                return None
            if not keepout_ok and any(rects_overlap(fp, k) for k in self.keepout):
                return None
            if is_obstacle and not self.connected_after(fp):
                return None
        obj = SceneObject(
            object_id=self.new_id(object_type, parts),
            object_type=object_type,
            parts=tuple(parts),
            rotation=float(round(yaw % 360.0, 3)),
            obstacle=is_obstacle,
            parent=parent.object_id if parent else None,
            tint=round(self.rng.uniform(0.88, 1.12), 3),
        )
        self.objects.append(obj)
        if is_obstacle:
            self.obstacles.append(fp)
            self.tall.append((fp, obj.box[4]))
        self.placement[obj.object_id] = (recipe, cx, cz, yaw, base_y)
        levels = sorted({s[4] for s in recipe.surfaces})
        for sx0, sz0, sx1, sz1, sy in recipe.surfaces:
            w = local_to_world((sx0, 0.0, sz0, sx1, 0.0, sz1), cx, cz, yaw, base_y)
            above = [y for y in levels if y > sy + 1e-6]
            headroom = (above[0] - sy - 0.04) if above else 0.6
            self.surfaces.append((obj, (w[0], w[2], w[3], w[5]), base_y + sy, headroom))
        return obj

    def place_against(self, object_type: str, recipe: Recipe, wall: Wall, s: float, **kw) -> SceneObject | None:
        """Back against ``wall``, its centre ``s`` metres along it, facing into the room."""
        s0, s1 = s - recipe.width / 2, s + recipe.width / 2
        y0 = kw.get("base_y", 0.0)
        if not wall.free(s0, s1, y0, y0 + recipe.height, margin=0.02):
            return None
        cx, cz = wall.point(s, recipe.depth / 2 + 0.02)
        obj = self.place(object_type, recipe, cx, cz, wall.yaw, **kw)
        if obj is not None:
            wall.busy.append((s0, s1, y0, y0 + recipe.height))
        return obj

    def place_on_wall(self, object_type: str, wall: Wall, s0: float, s1: float, y0: float, y1: float,
                      depth: float = 0.03, off: float = 0.0, reserve: bool = True) -> SceneObject | None:  # fmt: skip
        """A wall-mounted box (window, painting, switch) spanning s0..s1 along the wall and y0..y1 up."""
        if reserve and not wall.free(s0, s1, y0, y1, margin=0.08):
            return None
        band = self._band(wall, s0, s1, 0.7)
        if object_type not in ("Window", "Curtains", "Blinds") and any(
            rects_overlap(band, fp) and h > y0 - 0.05 for fp, h in self.tall
        ):
            return None  # would hang behind tall furniture
        recipe = Recipe(s1 - s0, depth, y1 - y0, [(-(s1 - s0) / 2, 0.0, -depth / 2, (s1 - s0) / 2, y1 - y0,
                                                   depth / 2)])  # fmt: skip
        cx, cz = wall.point((s0 + s1) / 2, off + depth / 2)
        obj = self.place(object_type, recipe, cx, cz, wall.yaw, base_y=y0, obstacle=False, keepout_ok=True,
                         check=False)  # fmt: skip
        if obj is not None and reserve:
            wall.busy.append((s0, s1, y0, y1))
        return obj

    def _band(self, wall: Wall, s0: float, s1: float, depth: float) -> Rect:
        p0, p1 = wall.point(s0, 0.0), wall.point(s1, depth)
        return (min(p0[0], p1[0]), min(p0[1], p1[1]), max(p0[0], p1[0]), max(p0[1], p1[1]))

    def add_keepout(self, wall: Wall, s0: float, s1: float, depth: float) -> None:
        self.keepout.append(self._band(wall, s0, s1, depth))

    # ---- the shell ------------------------------------------------------------------------------------------
    def add_door(self) -> Wall:
        walls = [w for w in self.walls if w.length >= 1.8]
        wall = self.rng.choice(walls)
        width = round(self.rng.uniform(0.85, 1.0), 2)
        s = self.rng.uniform(0.35 + width / 2, wall.length - 0.35 - width / 2)
        p0, p1 = wall.point(s - width / 2, 0.0), wall.point(s + width / 2, 0.045)
        self.structure.append((min(p0[0], p1[0]), 0.0, min(p0[1], p1[1]), max(p0[0], p1[0]), 2.1,
                               max(p0[1], p1[1])))  # fmt: skip
        wall.busy.append((s - width / 2 - 0.1, s + width / 2 + 0.1, 0.0, 2.2))
        self.add_keepout(wall, s - width / 2 - 0.15, s + width / 2 + 0.15, 0.95)
        # the light switch beside the door
        side = s + width / 2 + 0.2 if s + width / 2 + 0.35 < wall.length else s - width / 2 - 0.28
        self.place_on_wall("LightSwitch", wall, side, side + 0.08, 1.15, 1.27, depth=0.015, reserve=False)
        self.door_wall, self.door_s = wall, s
        return wall

    def add_windows(self) -> None:
        n = self.rng.randint(1, 3)
        for _ in range(40):
            if n == 0:
                break
            wall = self.rng.weighted(self.walls, [w.length for w in self.walls])
            width = self.rng.uniform(0.9, min(1.8, wall.length - 0.8))
            if width < 0.8:
                continue
            s0 = self.rng.uniform(0.4, wall.length - 0.4 - width)
            sill, top = self.rng.uniform(0.8, 1.0), min(self.wall_height - 0.25, self.rng.uniform(2.0, 2.3))
            if not wall.free(s0 - 0.35, s0 + width + 0.35, 0.0, self.wall_height):
                continue
            win = self.place_on_wall("Window", wall, s0, s0 + width, sill, top, depth=0.03)
            if win is None:
                continue
            n -= 1
            wall.busy[-1] = (s0 - 0.1, s0 + width + 0.1, sill - 0.05, self.wall_height)  # nothing tall in front
            kind = self.rng.weighted(["Curtains", "Blinds", None], [0.5, 0.3, 0.2])
            if kind == "Curtains":
                panel = self.rng.uniform(0.28, 0.4)
                rec_w = [(s0 - panel + 0.08, s0 + 0.08), (s0 + width - 0.08, s0 + width + panel - 0.08)]
                parts = []
                for a0, a1 in rec_w:
                    p0, p1 = wall.point(a0, 0.035), wall.point(a1, 0.09)
                    parts.append((min(p0[0], p1[0]), 0.06, min(p0[1], p1[1]), max(p0[0], p1[0]), top + 0.12,
                                  max(p0[1], p1[1])))  # fmt: skip
                self.objects.append(SceneObject(self.new_id("Curtains", parts), "Curtains", tuple(
                    tuple(round(v, 4) for v in p) for p in parts), wall.yaw, False, None,  # type: ignore[misc]
                    round(self.rng.uniform(0.88, 1.12), 3)))  # fmt: skip
                wall.busy += [(a0 - 0.05, a1 + 0.05, 0.0, self.wall_height) for a0, a1 in rec_w]
            elif kind == "Blinds":
                drop = self.rng.uniform(0.3, 0.7) * (top - sill)
                self.place_on_wall("Blinds", wall, s0 - 0.03, s0 + width + 0.03, top - drop, top + 0.05,
                                   depth=0.04, off=0.035, reserve=False)  # fmt: skip

    def add_floor(self) -> None:
        parts = [(r[0], -0.02, r[1], r[2], 0.0, r[3]) for r in self.floor_rects]
        self.objects.insert(0, SceneObject(self.new_id("Floor", parts), "Floor", tuple(parts), 0.0, False))

    def style(self) -> dict:
        kind = self.rng.weighted(list(FLOOR_STYLES), [0.5, 0.25, 0.25])
        return {
            "floor": kind,
            "floorColour": list(self.rng.choice(FLOOR_STYLES[kind])),
            "wallColour": list(self.rng.choice(WALL_COLOURS)),
            "ceilingColour": [0.95, 0.95, 0.93],
            "doorColour": list(self.rng.choice([(0.45, 0.3, 0.18), (0.85, 0.85, 0.82), (0.3, 0.22, 0.16)])),
        }

    def scene(self) -> Scene:
        return Scene(
            name=self.name,
            floor_rects=tuple(self.floor_rects),
            outline=tuple(self.outline),
            wall_height=self.wall_height,
            objects=tuple(self.objects),
            structure=tuple(self.structure),
            style=self.style(),
        )
