"""Top-down maps of a room: what a map shows (:class:`RoomMap`), where a world point lands on it
(:class:`MapTransform`) and the drawing of the room, the TV, the agents, their trails and their goal poses.

A map is built from one of two sources:

- :func:`map_from_scene`: the room's own geometry (floor outline, walls, the door) from
  :func:`colman.sim.rooms.room_geometry`, which only the embedded simulator can answer, with the objects taken
  from the event metadata (so a TV that the task placed for this episode, or removed, shows as it is);
- :func:`map_from_metadata`: backend metadata alone (reachable positions and object axis-aligned bounding boxes),
  for AI2-THOR scenes, whose wall geometry colman cannot read. The walls drawn are then the outline of the
  reachable cells (the free space an agent can stand on), not the room's real walls.

Coordinates follow AI2-THOR: ``x`` to the right and ``z`` forward; on the map ``x`` runs to the right and ``z``
upwards, so a rotation of 0 degrees (facing +z) points up and 90 degrees (facing +x) points right.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from colman.sim.rooms import RoomGeometry, agent_rgb, class_rgb

Rect = tuple[float, float, float, float]  # x0, z0, x1, z1 (metres)
Pose2D = tuple[float, float, float]  # x, z, rotation (degrees)

#: Object types on walls (their footprints are slivers along a wall): only windows are drawn, as wall marks.
WALL_DECOR = frozenset({"Painting", "Mirror", "Window", "Curtains", "Blinds", "LightSwitch"})
TV = "Television"

OUTSIDE = (46, 48, 54)
FLOOR = (196, 190, 176)
CELL = (232, 228, 216)
WALL = (24, 24, 28)
DOOR = (150, 96, 52)
WINDOW = (120, 180, 235)
TV_FILL = (12, 12, 16)
TV_EDGE = (255, 208, 0)
TV_LIFTED = (60, 220, 90)
HEADING = (16, 16, 16)


def agent_colour(i: int) -> tuple[int, int, int]:
    """The colour of agent ``i`` on maps and labels: the colour of its body in the embedded renderer's views."""
    return agent_rgb(i)


def class_colour(object_type: str) -> tuple[int, int, int]:
    """An object's fill colour: its class colour in the embedded renderer (grey for an unknown type)."""
    return class_rgb(object_type) or (150, 150, 150)


# ---- what a map shows -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MapObject:
    object_id: str
    object_type: str
    rect: Rect
    on_floor: bool  # stands on the floor (False: on a receptacle, such as a book on a shelf)


@dataclass(frozen=True)
class RoomMap:
    """A room as a top-down map shows it, in world metres."""

    name: str
    grid: float
    cells: np.ndarray  # (N, 2) world x, z of the reachable cell centres
    walls: np.ndarray  # (M, 4) segments xa, za, xb, zb
    outline: tuple[tuple[float, float], ...]  # the floor polygon; empty when only the cells are known
    doors: tuple[Rect, ...]
    objects: tuple[MapObject, ...]
    tv_id: str | None
    source: str  # "scene" (embedded geometry) | "metadata" (reachable cells and bounding boxes)

    @property
    def tv(self) -> MapObject | None:
        for o in self.objects:
            if o.object_id == self.tv_id:
                return o
        return None

    @property
    def bounds(self) -> Rect:
        """Everything the map draws: floor, cells (as squares) and floor-standing objects."""
        xs: list[float] = []
        zs: list[float] = []
        if self.outline:
            xs += [p[0] for p in self.outline]
            zs += [p[1] for p in self.outline]
        if len(self.cells):
            h = self.grid / 2
            xs += [float(self.cells[:, 0].min()) - h, float(self.cells[:, 0].max()) + h]
            zs += [float(self.cells[:, 1].min()) - h, float(self.cells[:, 1].max()) + h]
        for o in self.objects:
            if o.on_floor or o.object_id == self.tv_id:
                xs += [o.rect[0], o.rect[2]]
                zs += [o.rect[1], o.rect[3]]
        if not xs:
            return (0.0, 0.0, 1.0, 1.0)
        return (min(xs), min(zs), max(xs), max(zs))


def _aabb_rect(obj: Mapping) -> Rect:
    box = obj.get("axisAlignedBoundingBox") or {}
    c, s = box.get("center"), box.get("size")
    if c is None or s is None:  # no box: a point at the object's position
        p = obj["position"]
        return (float(p["x"]), float(p["z"]), float(p["x"]), float(p["z"]))
    return (float(c["x"]) - float(s["x"]) / 2, float(c["z"]) - float(s["z"]) / 2,
            float(c["x"]) + float(s["x"]) / 2, float(c["z"]) + float(s["z"]) / 2)  # fmt: skip


def objects_from_metadata(objects: Iterable[Mapping]) -> tuple[MapObject, ...]:
    """Map objects from AI2-THOR-shaped object metadata (the floor itself is left out)."""
    out = []
    for o in objects:
        if o["objectType"] == "Floor":
            continue
        parents = o.get("parentReceptacles") or []
        out.append(MapObject(str(o["objectId"]), str(o["objectType"]), _aabb_rect(o), not parents))
    return tuple(out)


def _first_tv(objects: Sequence[MapObject]) -> str | None:
    tvs = sorted(o.object_id for o in objects if o.object_type == TV)
    return tvs[0] if tvs else None


def cells_array(reachable: Iterable[Mapping] | np.ndarray | None) -> np.ndarray:
    """(N, 2) x, z of reachable positions given as ``{"x", "z"}`` dicts or an array."""
    if reachable is None:
        return np.zeros((0, 2))
    if isinstance(reachable, np.ndarray):
        return reachable.reshape(-1, 2).astype(float)
    return np.asarray([(float(p["x"]), float(p["z"])) for p in reachable], dtype=float).reshape(-1, 2)


def cell_outline(cells: np.ndarray, grid: float) -> np.ndarray:
    """Edges (M, 4) between a reachable cell's square and a square that is not reachable: the free-space outline."""
    if not len(cells):
        return np.zeros((0, 4))
    origin = cells[0] - np.round(cells[0] / grid) * grid
    keys = {tuple(k) for k in np.round((cells - origin) / grid).astype(int).tolist()}
    h = grid / 2
    segs = []
    for i, j in sorted(keys):
        x, z = origin[0] + i * grid, origin[1] + j * grid
        if (i + 1, j) not in keys:
            segs.append((x + h, z - h, x + h, z + h))
        if (i - 1, j) not in keys:
            segs.append((x - h, z - h, x - h, z + h))
        if (i, j + 1) not in keys:
            segs.append((x - h, z + h, x + h, z + h))
        if (i, j - 1) not in keys:
            segs.append((x - h, z - h, x + h, z - h))
    return np.asarray(segs, dtype=float).reshape(-1, 4)


def map_from_metadata(objects: Iterable[Mapping], reachable: Iterable[Mapping] | np.ndarray, grid: float, *,
                      name: str = "", tv_id: str | None = None) -> RoomMap:  # fmt: skip
    """A map from backend metadata alone (works for AI2-THOR): reachable cells, their outline, object boxes."""
    cells = cells_array(reachable)
    objs = objects_from_metadata(objects)
    return RoomMap(name, float(grid), cells, cell_outline(cells, grid), (), (), objs, tv_id or _first_tv(objs),
                   "metadata")  # fmt: skip


def map_from_scene(room: RoomGeometry, objects: Iterable[Mapping],
                   reachable: Iterable[Mapping] | np.ndarray | None = None, *, grid: float = 0.25,
                   tv_id: str | None = None) -> RoomMap:  # fmt: skip
    """A map from a room's geometry (:func:`colman.sim.rooms.room_geometry`: its outline, walls and door), with
    the objects of ``objects`` metadata (the room as the backend has it now)."""
    objs = objects_from_metadata(objects)
    return RoomMap(room.name, float(grid), cells_array(reachable), room.walls, room.outline, room.doors, objs,
                   tv_id or _first_tv(objs), "scene")  # fmt: skip


# ---- where things land ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MapTransform:
    """World (x, z) metres -> image (u, v) pixels: u = margin + (x - x0) * scale, v = margin + (z1 - z) * scale.

    (u, v) are continuous coordinates: the pixel that shows the point is (floor(u), floor(v)).
    """

    x0: float
    z1: float
    scale: float  # pixels per metre
    margin: int
    width: int
    height: int

    @classmethod
    def fit(cls, bounds: Rect, height: int, *, max_width: int | None = None, margin: int = 6) -> MapTransform:
        """The largest scale at which ``bounds`` fits ``height`` pixels (and ``max_width``, when given)."""
        dx = max(bounds[2] - bounds[0], 1e-6)
        dz = max(bounds[3] - bounds[1], 1e-6)
        scale = (height - 2 * margin) / dz
        if max_width is not None:
            scale = min(scale, (max_width - 2 * margin) / dx)
        width = int(math.ceil(dx * scale)) + 2 * margin
        if max_width is not None:
            width = min(width, max_width)
        return cls(bounds[0], bounds[3], float(scale), margin, width, int(height))

    def to_pixel(self, x: float, z: float) -> tuple[float, float]:
        return (self.margin + (x - self.x0) * self.scale, self.margin + (self.z1 - z) * self.scale)

    def rect(self, r: Rect) -> tuple[float, float, float, float]:
        """A world rectangle as PIL's (left, top, right, bottom)."""
        u0, v0 = self.to_pixel(r[0], r[3])
        u1, v1 = self.to_pixel(r[2], r[1])
        return (u0, v0, u1, v1)


def heading(rotation: float) -> tuple[float, float]:
    """Unit (du, dv) on the map for a rotation in degrees (0 faces +z: up; 90 faces +x: right)."""
    a = math.radians(rotation)
    return (math.sin(a), -math.cos(a))


# ---- drawing ----------------------------------------------------------------------------------------------------
def draw_room(room: RoomMap, t: MapTransform, *, small_objects: bool = False) -> Image.Image:
    """The static part of the map: outside, floor, reachable cells, furniture, walls, door and windows.

    The TV is not drawn here (it moves between episodes and is lifted): :func:`draw_tv` draws it on each frame.
    """
    img = Image.new("RGB", (t.width, t.height), OUTSIDE)
    d = ImageDraw.Draw(img)
    if room.outline:
        d.polygon([t.to_pixel(x, z) for x, z in room.outline], fill=FLOOR)
    h = room.grid / 2 - room.grid * 0.06  # a hairline of floor colour between cells shows the grid
    for x, z in room.cells:
        d.rectangle(t.rect((x - h, z - h, x + h, z + h)), fill=CELL)
    for o in sorted(room.objects, key=lambda o: -(o.rect[2] - o.rect[0]) * (o.rect[3] - o.rect[1])):
        if o.object_id == room.tv_id or o.object_type in WALL_DECOR or not (o.on_floor or small_objects):
            continue
        c = class_colour(o.object_type)
        d.rectangle(t.rect(o.rect), fill=c, outline=tuple(int(v * 0.6) for v in c))
    wall_px = max(2, int(round(t.scale * 0.06)))
    for xa, za, xb, zb in room.walls:
        d.line([t.to_pixel(xa, za), t.to_pixel(xb, zb)], fill=WALL, width=wall_px)
    for o in room.objects:
        if o.object_type == "Window":
            d.rectangle(t.rect(o.rect), fill=WINDOW)
    for r in room.doors:
        d.rectangle(t.rect(r), fill=DOOR)
    return img


def draw_tv(img: Image.Image, room: RoomMap, t: MapTransform, *, lifted: bool = False) -> None:
    tv = room.tv
    if tv is None:
        return
    d = ImageDraw.Draw(img)
    d.rectangle(t.rect(tv.rect), fill=TV_FILL, outline=TV_LIFTED if lifted else TV_EDGE, width=2)


def agent_radius(t: MapTransform, grid: float) -> float:
    """Disc radius of an agent on the map: 0.4 of a cell, at least 3 pixels."""
    return max(3.0, 0.4 * grid * t.scale)


def draw_agent(img: Image.Image, t: MapTransform, pose: Pose2D, colour: tuple[int, int, int], grid: float) -> None:
    """A disc in the agent's colour centred on its position, with a dark arrowhead on the side it faces.

    The arrowhead starts at 0.9 of the radius, so the pixels around the centre are always the agent's colour.
    """
    d = ImageDraw.Draw(img)
    u, v = t.to_pixel(pose[0], pose[1])
    r = agent_radius(t, grid)
    d.ellipse((u - r, v - r, u + r, v + r), fill=colour, outline=HEADING)
    du, dv = heading(pose[2])
    pu, pv = -dv, du  # perpendicular
    tip = (u + du * r * 1.8, v + dv * r * 1.8)
    base = (u + du * r * 0.9, v + dv * r * 0.9)
    w = r * 0.6
    d.polygon([tip, (base[0] + pu * w, base[1] + pv * w), (base[0] - pu * w, base[1] - pv * w)], fill=HEADING)


def draw_goal(img: Image.Image, t: MapTransform, pose: Pose2D, colour: tuple[int, int, int], grid: float) -> None:
    """A goal pose: a ring in the agent's colour with a tick towards the rotation the agent must face."""
    d = ImageDraw.Draw(img)
    u, v = t.to_pixel(pose[0], pose[1])
    r = agent_radius(t, grid) * 1.15
    d.ellipse((u - r, v - r, u + r, v + r), outline=colour, width=2)
    du, dv = heading(pose[2])
    d.line([(u + du * r, v + dv * r), (u + du * r * 1.7, v + dv * r * 1.7)], fill=colour, width=2)


def draw_trail(img: Image.Image, t: MapTransform, points: Sequence[tuple[float, float]],
               colour: tuple[int, int, int]) -> None:  # fmt: skip
    """The path an agent walked so far (cell centres it stood on), in a lighter shade of its colour."""
    if len(points) < 2:
        return
    light = tuple(int(c + (255 - c) * 0.35) for c in colour)
    ImageDraw.Draw(img).line([t.to_pixel(x, z) for x, z in points], fill=light, width=2, joint="curve")


def draw_state(background: Image.Image, room: RoomMap, t: MapTransform, poses: Sequence[Pose2D], *,
               trails: Sequence[Sequence[tuple[float, float]]] = (), goals: Sequence[Pose2D] | None = None,
               lifted: bool = False) -> Image.Image:  # fmt: skip
    """One map frame: a copy of ``background`` with the TV, goal poses, trails and agents drawn on it."""
    img = background.copy()
    draw_tv(img, room, t, lifted=lifted)
    for i, g in enumerate(goals or ()):
        draw_goal(img, t, g, agent_colour(i), room.grid)
    for i, tr in enumerate(trails):
        draw_trail(img, t, tr, agent_colour(i))
    for i, p in enumerate(poses):
        draw_agent(img, t, p, agent_colour(i), room.grid)
    return img
