"""The world at one step that events read: agent poses and bodies, and the :class:`Snapshot` of a step.

A snapshot holds the object table (:mod:`colman.sim.embedded.controller.table`), the agents' poses and the
view cache. Objects of the *moving* types (the TV, and any object that was created or teleported) are drawn
over cached views of everything else, so placing a TV for an episode never invalidates the cache; the static
views are cached per discrete pose (x, z, yaw, horizon) in a byte-bounded LRU, one per process
(:mod:`colman.sim.embedded.rendering.views`), shared by all the scenes and all the controllers of the process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from colman.sim.embedded.controller.table import BODY_BASE, HEAD_BASE, MAX_AGENTS, VISOR_BASE, ObjectTable
from colman.sim.embedded.geometry import AGENT_BLOCK_DISTANCE
from colman.sim.embedded.rendering.buffers import Palette, Parts, View
from colman.sim.embedded.rendering.camera import Camera
from colman.sim.embedded.rendering.render import Renderer
from colman.sim.embedded.rendering.shading import PLAIN, TEX_RES, TEXTURES
from colman.sim.embedded.rendering.sprites import Sprite
from colman.sim.embedded.rendering.views import ViewCache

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
