"""The state of a loaded room that events read: objects (an immutable table), agent poses, the view cache.

Id buffer layout: 0 walls, 1 ceiling, 2 door, then agent bodies, heads and visors (4 each), then the
objects in the order they entered the room (``OBJ_BASE + k``). Objects of the *moving* types (the TV, and
any object that was created or teleported) are drawn over cached views of everything else, so placing a TV
for an episode never invalidates the cache; the static views are cached per discrete pose
(x, z, yaw, horizon) in a byte-bounded LRU, one per process (:mod:`colman.sim.embedded.rendering.views`), shared by all
the scenes and all the controllers of the process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from colman.sim.embedded.controller.metadata import Entries, StaticEntries, meta_base
from colman.sim.embedded.geometry import AGENT_BLOCK_DISTANCE
from colman.sim.embedded.rendering.buffers import Palette, Parts, View
from colman.sim.embedded.rendering.camera import Camera
from colman.sim.embedded.rendering.render import ID_CEIL, ID_DOOR, ID_WALL, Renderer
from colman.sim.embedded.rendering.shading import (
    AGENT_COLOURS,
    CLASS_STYLE,
    FLOOR_PATTERNS,
    PANEL,
    PLAIN,
    TEX_RES,
    TEXTURES,
    WALL,
)
from colman.sim.embedded.rendering.sprites import Sprite
from colman.sim.embedded.rendering.views import ViewCache
from colman.sim.embedded.rooms.scene import Scene, SceneObject

MAX_AGENTS = 4
BODY_BASE, HEAD_BASE, VISOR_BASE = 3, 3 + MAX_AGENTS, 3 + 2 * MAX_AGENTS
OBJ_BASE = 3 + 3 * MAX_AGENTS
CAMERA_HEIGHT = 1.5  # metres (AI2-THOR's default agent: about 1.5 m)
AGENT_Y = 0.9  # the y AI2-THOR reports for a standing agent's position (body centre)
#: Half the side of an agent's torso: 7/64 m, just under AGENT_BLOCK_DISTANCE / 2 (bodies never overlap when agents
#: do not block each other). The body's x/z sizes are dyadic (k / 256 m), so on the 0.25 m grid a body's float32
#: offsets from a camera are exact and depend only on the relative pose: the same sprite serves everywhere.
BODY_HALF = 7 / 64
HEAD_HALF = 11 / 128  # ~0.8 of the torso
VISOR_AHEAD, VISOR_HALF = 23 / 256, 13 / 256  # the visor's centre sits just inside the torso's front face
assert BODY_HALF <= AGENT_BLOCK_DISTANCE / 2


@dataclass(frozen=True)
class Pose:
    x: float
    z: float
    rotation: float
    horizon: float

    def key(self) -> tuple[int, int, int, int]:
        k = self.__dict__.get("_key")  # derived values are cached on the (immutable) pose, not fields
        if k is None:
            k = self.__dict__["_key"] = (round(self.x * 1000), round(self.z * 1000),
                                         round(self.rotation * 1000) % 360000, round(self.horizon * 1000))  # fmt: skip
        return k

    def forward(self) -> tuple[float, float]:
        """(sin, cos) of the yaw: the x/z direction the pose faces (math.sin/cos, for the wedge test)."""
        f = self.__dict__.get("_fwd")
        if f is None:
            a = math.radians(self.rotation)
            f = self.__dict__["_fwd"] = (math.sin(a), math.cos(a))
        return f

    def eye(self) -> np.ndarray:
        """The camera position (x, CAMERA_HEIGHT, z); one read-only array per pose."""
        e = self.__dict__.get("_eye")
        if e is None:
            e = self.__dict__["_eye"] = np.array([self.x, CAMERA_HEIGHT, self.z])
            e.flags.writeable = False
        return e


def _body(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """An agent body's boxes at ``pose``: lo/hi (2, 3, 3) float32, and the same as float64; cached on the pose."""
    b = pose.__dict__.get("_body")
    if b is None:
        x, z, h, g, v = pose.x, pose.z, BODY_HALF, HEAD_HALF, VISOR_HALF
        a = np.radians(pose.rotation)
        fx, fz = float(np.sin(a)), float(np.cos(a))  # numpy's sin/cos (as ever), as Python floats (a faster array)
        vx, vz = x + fx * VISOR_AHEAD, z + fz * VISOR_AHEAD
        lohi = np.array([[[x - h, 0.0, z - h], [x - g, 1.36, z - g], [vx - v, 1.47, vz - v]],
                         [[x + h, 1.36, z + h], [x + g, 1.62, z + g], [vx + v, 1.55, vz + v]]],
                        np.float32)  # fmt: skip
        lohi.flags.writeable = False
        b = pose.__dict__["_body"] = (lohi, lohi.astype(np.float64))
    return b


_AGENT_IDS = [np.array([BODY_BASE + j, HEAD_BASE + j, VISOR_BASE + j], np.int16) for j in range(MAX_AGENTS)]


def agent_parts(agent: int, pose: Pose) -> Parts:
    """An agent's body as three boxes: torso, head, and a dark visor on the side it faces."""
    lohi, _ = _body(pose)
    return Parts(lohi[0], lohi[1], _AGENT_IDS[agent])


def object_parts(objects: list[SceneObject], ids: list[int]) -> Parts:
    boxes = [(b, i) for o, i in zip(objects, ids, strict=True) if o.object_type != "Floor" for b in o.parts]
    if not boxes:
        return Parts.empty()
    arr = np.asarray([b for b, _ in boxes], dtype=np.float32)
    return Parts(arr[:, :3].copy(), arr[:, 3:].copy(), np.asarray([i for _, i in boxes], dtype=np.int16))


def make_palette(scene: Scene, registry: list[SceneObject]) -> Palette:
    n = OBJ_BASE + len(registry)
    base = np.zeros((n, 3), np.float32)
    pat = np.zeros(n, np.int32)
    st = scene.style
    base[ID_WALL], pat[ID_WALL] = st.get("wallColour", (0.88, 0.86, 0.8)), WALL
    base[ID_CEIL], pat[ID_CEIL] = st.get("ceilingColour", (0.95, 0.95, 0.93)), PLAIN
    base[ID_DOOR], pat[ID_DOOR] = st.get("doorColour", (0.45, 0.3, 0.18)), PANEL
    for a in range(MAX_AGENTS):
        c = np.asarray(AGENT_COLOURS[a])
        base[BODY_BASE + a], base[HEAD_BASE + a], base[VISOR_BASE + a] = c, np.minimum(c * 1.25, 1.0), (0.05,) * 3
        pat[BODY_BASE + a] = pat[HEAD_BASE + a] = pat[VISOR_BASE + a] = PLAIN  # untextured (agent sprites rely on it)
    for k, o in enumerate(registry):
        rgb, p = CLASS_STYLE[o.object_type]
        if o.object_type == "Floor":
            rgb, p = st.get("floorColour", rgb), FLOOR_PATTERNS.get(st.get("floor", "planks"), p)
        base[OBJ_BASE + k] = np.asarray(rgb) * o.tint
        pat[OBJ_BASE + k] = p
    return Palette(np.clip(base, 0, 1), pat)


class ObjectTable:
    """The objects present in the room at one moment (immutable; a change makes a new table)."""

    def __init__(self, scene: Scene, registry: list[SceneObject], present: list[int], moving: frozenset[int]) -> None:
        self.scene = scene
        self.registry = registry
        self.present = present  # registry indices, in metadata order
        self.moving = moving  # registry indices drawn over the cache
        self.objects = [registry[k] for k in present]
        self.ids = np.array([OBJ_BASE + k for k in present], dtype=np.int64)
        static = [k for k in present if k not in moving]
        # what a static view's pixels depend on besides the camera and the pose: the room's shell and style, and each
        # static object's place, class and tint (colours); views are shared by every controller of the process
        # (process_views), so two rooms of one name but different contents must not meet under one key
        room = (scene.floor_rects, scene.wall_height, scene.structure, repr(sorted(scene.style.items())))
        content = tuple((k, registry[k].object_type, registry[k].tint, registry[k].parts) for k in static)
        self.static_key = f"{scene.name}:{hash((room, content))}"
        structure = Parts(np.asarray([b[:3] for b in scene.structure], np.float32).reshape(-1, 3),
                          np.asarray([b[3:] for b in scene.structure], np.float32).reshape(-1, 3),
                          np.full(len(scene.structure), ID_DOOR, np.int16))  # fmt: skip
        self.static_parts = Parts.concat(
            [structure, object_parts([registry[k] for k in static], [OBJ_BASE + k for k in static])]
        )
        mv = [k for k in present if k in moving]
        self.moving_parts = object_parts([registry[k] for k in mv], [OBJ_BASE + k for k in mv])
        self.moving_lohi64 = np.stack([self.moving_parts.lo, self.moving_parts.hi]).astype(np.float64)
        self.moving_circle: tuple[float, float, float] | None = None  # centre x, z and radius holding them
        if len(self.moving_parts):
            lo, hi = self.moving_parts.lo.min(axis=0).tolist(), self.moving_parts.hi.max(axis=0).tolist()
            cx, cz = (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2
            self.moving_circle = (cx, cz, math.hypot(hi[0] - lo[0], hi[2] - lo[2]) / 2 + 0.02)
        self.full_key = f"{self.static_key}+{hash(tuple((k, registry[k].parts) for k in mv))}"
        self.dist_cache: dict[tuple[float, float], np.ndarray] = {}
        self.layer_cache: dict[tuple, View] = {}  # static + moving objects, per pose (this table only)
        self.layer_bytes = 0  # of the layers that are not the static view itself
        self.layer_budget = 0  # bytes of layers kept (set by the controller: a quarter of its cacheMB)
        self.tv_memo: tuple | None = None  # (palette, content id, keep) of the moving objects (Snapshot.tv_sprite)
        self.objects_memo: dict[tuple, list] = {}  # metadata["objects"] lists of cached views (events.py)
        self.entries: dict[tuple, Entries] = {}  # per position: objects' metadata entries (metadata.py)
        self.static_rows = [i for i, k in enumerate(present) if k not in moving]
        self.moving_rows = [i for i, k in enumerate(present) if k in moving]
        self.moving_last = self.static_rows == list(range(len(static)))
        self.static_of = [-1] * len(present)  # row -> index among the static rows (-1: a moving object)
        for j, r in enumerate(self.static_rows):
            self.static_of[r] = j
        # shared with the next table if it has the same static objects (see share_static)
        self.static_entries = StaticEntries(tuple(registry[k] for k in static))
        self.memo_keep: list[View] = []
        boxes = np.asarray([o.box for o in self.objects], dtype=float).reshape(-1, 6)
        self.footprints = boxes[:, [0, 2, 3, 5]]
        self.obstacles = np.asarray([o.footprint for o in self.objects if o.obstacle], dtype=float).reshape(-1, 4)
        self.by_id = {o.object_id: i for i, o in enumerate(self.objects)}
        self.object_ids = [o.object_id for o in self.objects]
        self.meta_base = [meta_base(o) for o in self.objects]

    def share_static(self, old: ObjectTable) -> None:
        """Take over ``old``'s static objects' metadata entries if this table has the same static objects."""
        if old.scene is self.scene and old.static_entries.objects == self.static_entries.objects:
            self.static_entries = old.static_entries

    def index(self, object_id: str) -> int | None:
        return self.by_id.get(object_id)

    def hidden_template(self) -> list[dict[str, Any]]:
        """Each object's entry as not visible at distance 0 (copied per position: a dict copy beats ``{**base}``)."""
        t = self.__dict__.get("_hidden")
        if t is None:
            t = self._hidden = [{**b, "visible": False, "distance": 0.0} for b in self.meta_base]
        return t


#: Where agent sprites are shaded from: only the eye height matters to an untextured body's colours (the
#: texture lookup of PLAIN is 1 everywhere), so any x/z gives the same pixels as the camera's own.
_SHADE_EYE = np.array([0.0, CAMERA_HEIGHT, 0.0])
assert (
    float(np.min(TEXTURES[: TEX_RES * TEX_RES])) == float(np.max(TEXTURES[: TEX_RES * TEX_RES])) == 1.0 and PLAIN == 0
)


class Snapshot:
    """Everything an event needs to compute its frame and metadata later: the world at the time of the step."""

    __slots__ = ("renderer", "camera", "cache", "table", "poses", "visible_agents", "visibility_distance", "views")

    def __init__(self, renderer: Renderer, camera: Camera, cache: ViewCache, table: ObjectTable,
                 poses: tuple[Pose, ...], visible_agents: bool, visibility_distance: float) -> None:  # fmt: skip
        self.renderer = renderer
        self.camera = camera
        self.cache = cache
        self.table = table
        self.poses = poses
        self.visible_agents = visible_agents
        self.visibility_distance = visibility_distance
        self.views: dict[int, tuple[View, View, list[tuple]]] = {}  # per agent, once computed (see view_for)

    def static_view(self, pose: Pose) -> View:
        """The view of everything that does not move, from the cache or rendered now."""
        key = (self.table.static_key, self.camera.key, pose.key())
        view = self.cache.get(key)
        if view is None:
            view = self.renderer.render(pose.eye(), pose.rotation, pose.horizon, self.table.static_parts, rgb=True)
            self.cache.put(key, view)
        return view

    def layered_view(self, pose: Pose) -> View:
        """The static view with the moving objects (the TV) pasted in.

        Kept per object table (that is, per episode: a new TV makes a new table), so per-episode layers
        never push the long-lived static views out of the LRU; a pose whose view shows no moving object
        reuses the static view itself. The moving objects are drawn as a sprite at their true place (their
        texture depends on it) and pasted with a depth test, so the layer costs O(the TV's screen area).
        """
        key = (self.camera.key, pose.key())
        table = self.table
        layers = table.layer_cache
        view = layers.get(key)
        if view is None:
            view = static = self.static_view(pose)
            if table.moving_circle is not None and _may_see(pose, *table.moving_circle, self.camera.tan_h):
                sp = self.tv_sprite(pose)
                if sp is not None:
                    view, _ = self.renderer.paste(static, [sp], rgb=True)
            # per-episode layers get a quarter of the controller's cacheMB (none with cacheMB=0: a static view kept
            # here would be kept alive too)
            n = 0 if view is static else view.nbytes
            if table.layer_budget > 0 and table.layer_bytes + n <= table.layer_budget:
                layers[key] = view
                table.layer_bytes += n
        return view

    def tv_sprite(self, pose: Pose) -> Sprite | None:
        """The moving objects (the TV) seen from ``pose``: drawn now, or the sprite an earlier episode drew.

        A TV sprite depends on the camera, the exact pose (the texture follows the world position) and the
        moving parts' boxes, ids and palette rows, nothing else; a static scene brings the same TV back every
        episode, so its sprites are kept across episodes under that content (:meth:`ViewCache.content_id
        <colman.sim.embedded.rendering.views.ViewCache.content_id>`: only contents met before, which a dynamic
        episode's new TV placement is not). A kept sprite is the very one drawing it now would give.
        """
        table, renderer = self.table, self.renderer
        memo = table.tv_memo
        if memo is None or memo[0] is not renderer.palette:
            memo = table.tv_memo = (renderer.palette, *self.cache.content_id(tv_content(table, renderer.palette)))
        keep, key = memo[2], None
        if keep:
            key = (memo[1], self.camera.key, pose.x, pose.z, pose.rotation, pose.horizon)
            sp = self.cache.tv_sprites.get(key, False)
            if sp is not False:
                return sp  # type: ignore[return-value]
        eye = pose.eye()
        q = (table.moving_lohi64 - eye).astype(np.float32)  # = offsets(moving parts, eye)
        sp = renderer.sprite_pixels(eye, pose.rotation, pose.horizon, table.moving_parts, q=q)
        if keep:
            self.cache.put_tv_sprite(key, sp)  # type: ignore[arg-type]
        return sp

    def agent_sprite(self, j: int, cam: Pose, other: Pose) -> Sprite | None:
        """Agent j's body seen from ``cam``: exactly what a full render draws, cached by what determines it.

        A body's pixels depend only on the camera orientation and on its boxes' float32 offsets from the
        camera (:func:`~colman.sim.embedded.rendering.sprites.offsets`), and its colours on those and the eye height:
        bodies are plain (untextured) and the same colour in every room. So the sprite is keyed by the
        offsets' bytes: the same relative pose gives the same key wherever the pair stands (unless float32
        rounds the offsets differently there, in which case it is drawn again), and the frame is always
        bit-identical to drawing everything at once.
        """
        lohi, lohi64 = _body(other)
        q = (lohi64 - cam.eye()).astype(np.float32)  # = offsets(agent_parts(j, other), cam.eye())
        key = (self.camera.key, j, cam.rotation, cam.horizon, q.tobytes())
        store = self.cache.agent_sprites
        sp = store.get(key, False)
        if sp is False:
            parts = Parts(lohi[0], lohi[1], _AGENT_IDS[j])
            sp = self.renderer.sprite_pixels(_SHADE_EYE, cam.rotation, cam.horizon, parts, q=q, plain=True)
            self.cache.put_sprite(key, sp)
        return sp  # type: ignore[return-value]

    def view_for(self, agent: int) -> tuple[View, View, list[tuple]]:
        """(final view, the cached view under it, the other agents' pixels to paste into its RGB), memoised."""
        v = self.views.get(agent)
        if v is None:
            v = self.views[agent] = self._view_for(agent)
        return v

    def _view_for(self, agent: int) -> tuple[View, View, list[tuple]]:
        pose = self.poses[agent]
        base = self.layered_view(pose)
        if not self.visible_agents or len(self.poses) == 1:
            return base, base, []
        tan_h = self.camera.tan_h
        sprites = []
        for j, p in enumerate(self.poses):
            if j == agent or not _may_see(pose, p.x, p.z, BODY_REACH, tan_h):
                continue
            sp = self.agent_sprite(j, pose, p)
            if sp is not None:
                sprites.append(sp)
        if not sprites:
            return base, base, []
        view, drawn = self.renderer.paste(base, sprites)
        return view, base, drawn

    def distances(self, pose: Pose) -> np.ndarray:
        """Horizontal distance from the agent to the nearest point of each object's footprint (the visibility rule)."""
        key = (pose.x, pose.z)
        d = self.table.dist_cache.get(key)
        if d is None:
            fp = self.table.footprints
            dx = np.maximum(np.maximum(fp[:, 0] - pose.x, 0.0), pose.x - fp[:, 2])
            dz = np.maximum(np.maximum(fp[:, 1] - pose.z, 0.0), pose.z - fp[:, 3])
            d = np.hypot(dx, dz)
            if len(self.table.dist_cache) < 20000:
                self.table.dist_cache[key] = d
        return d


def tv_content(table: ObjectTable, palette: Palette) -> tuple[bytes, ...]:
    """What a moving-object sprite depends on besides the camera and the pose: boxes, ids, colours, patterns."""
    mp = table.moving_parts
    return (mp.lo.tobytes(), mp.hi.tobytes(), mp.ids.tobytes(), palette.base[mp.ids].tobytes(),
            palette.pattern[mp.ids].tobytes())  # fmt: skip


#: Radius (m) around an agent's centre that holds its whole body (torso, head, visor), for :func:`_may_see`.
BODY_REACH = BODY_HALF * 1.5 + 0.02


def _may_see(cam: Pose, x: float, z: float, r: float, tan_h: float) -> bool:
    """False only if a vertical cylinder (centre x, z, radius r) is surely outside the view (a cheap 2D wedge test).

    Level, a point's screen column depends only on its x/z, so a circle wholly outside the horizontal field of
    view (or behind the camera) has no pixel at any height.
    """
    if cam.horizon != 0.0:
        return True  # a pitched camera widens at the top and bottom; just draw
    fx, fz = cam.forward()
    rx, rz = fz, -fx
    dx, dz = x - cam.x, z - cam.z
    f, lat = dx * fx + dz * fz, dx * rx + dz * rz
    if f + r < 0.0:
        return False
    return abs(lat) - r * math.sqrt(1.0 + tan_h * tan_h) <= f * tan_h
