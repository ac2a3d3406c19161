"""Ray casting of the room shell and of axis-aligned boxes with numpy; frames, depth and instance ids.

A view is drawn in two steps. The *shell* (floor, ceiling and walls of the possibly L-shaped room) is
solved analytically for every pixel: the floor/ceiling hit depends only on the row, the wall hit (exit of the
union of floor rectangles) only on the column when the camera is level. Then every *part* (a box of an
object, of the door, or of another agent's body) is slab-tested only inside its projected screen rectangle
and kept where it is nearer than what is already there (a z-buffer). Ids, depth and colours come out of one
final pass that finds each pixel's face normal and shades it (:mod:`colman.sim.embedded.rendering.shading`).

:class:`Renderer` also *composites* (:mod:`colman.sim.embedded.rendering.sprites`): it draws a few moving parts (the TV,
the other agents) alone as sprites, then pastes them over a cached view of the static parts where they are
nearer; the result is bit-identical to drawing everything at once.
:func:`render_naive` is the simple straightforward renderer (every part tested on every pixel, nothing
cached) that the benchmark compares against and the tests use as the reference picture.
"""

from __future__ import annotations

import numpy as np

from colman.sim.embedded.rendering.buffers import Palette, Parts, View
from colman.sim.embedded.rendering.camera import NEAR, Camera, Rays
from colman.sim.embedded.rendering.shading import Work, shade
from colman.sim.embedded.rendering.sprites import SpriteDrawing

# shell codes in the part buffer (parts are >= 0)
WALL_Z, WALL_X, CEIL, FLOOR = -4, -3, -2, -1
ALL = slice(None)
# ids of the structure in the id buffer
ID_WALL, ID_CEIL, ID_DOOR = 0, 1, 2


class Renderer(SpriteDrawing):
    """Draws views of one room at one resolution. ``floor_rects`` (R, 4), ``wall_height`` metres.

    Buffers while drawing: ``t`` depth (float32), ``code`` shell code or part index (int32), and ``axis``, the
    axis (0 x, 1 y, 2 z) of the face each pixel sees, recorded by the slab that gave the entry point.
    """

    def __init__(self, camera: Camera, floor_rects: np.ndarray, wall_height: float, floor_id: int,
                 palette: Palette) -> None:  # fmt: skip
        self.cam = camera
        self.floor_rects = [tuple(float(v) for v in r) for r in np.asarray(floor_rects).reshape(-1, 4)]
        self.wall_height = float(wall_height)
        self.floor_id = int(floor_id)
        self.palette = palette
        self.shell_ids = np.array([ID_WALL, ID_WALL, ID_CEIL, floor_id], dtype=np.int16)  # index = code + 4
        self.works: dict[tuple[int, ...], Work] = {}  # shading scratch arrays per frame shape

    # ---- the shell ------------------------------------------------------------------------------------------
    def shell(self, rays: Rays, o: np.ndarray, region: tuple[int, int, int, int] | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Depth (h, w) float32, shell code (h, w) int32 and face axis (h, w) int8 of floor, ceiling and walls."""
        r0, r1, c0, c1 = region or (0, self.cam.height, 0, self.cam.width)
        ix, iy, iz = (rays.sub(a, r0, r1, c0, c1) for a in (rays.ix, rays.iy, rays.iz))
        dy = rays.sub(rays.dy, r0, r1, c0, c1)
        ox, oy, oz = float(o[0]), float(o[1]), float(o[2])
        t_fc = np.where(dy < 0, (0.0 - oy) * iy, (self.wall_height - oy) * iy)
        exits, enters, axes = [], [], []
        for x0, z0, x1, z1 in self.floor_rects:
            ax, bx = (x0 - ox) * ix, (x1 - ox) * ix
            az, bz = (z0 - oz) * iz, (z1 - oz) * iz
            ex, ez = np.maximum(ax, bx), np.maximum(az, bz)
            exits.append(np.minimum(ex, ez))
            enters.append(np.maximum(np.minimum(ax, bx), np.minimum(az, bz)))
            axes.append(ex < ez)
        home = next((k for k, (x0, z0, x1, z1) in enumerate(self.floor_rects) if x0 < ox < x1 and z0 < oz < z1), 0)
        t_wall, axis = exits[home], axes[home]
        for _ in range(len(self.floor_rects) - 1):  # walk into overlapping rectangles (L-shaped rooms)
            for k in range(len(self.floor_rects)):
                if k == home:
                    continue
                go = (enters[k] <= t_wall + 1e-4) & (exits[k] > t_wall) & (enters[k] <= exits[k])
                t_wall, axis = np.where(go, exits[k], t_wall), np.where(go, axes[k], axis)
        floor = t_fc < t_wall
        t = np.minimum(t_fc, t_wall).astype(np.float32)
        code = np.where(floor, np.where(dy < 0, FLOOR, CEIL), np.where(axis, WALL_X, WALL_Z)).astype(np.int32)
        face = np.where(floor, 1, np.where(axis, 0, 2)).astype(np.int8)
        shape = t.shape
        if code.shape != shape:
            code, face = np.ascontiguousarray(np.broadcast_to(code, shape)), np.ascontiguousarray(
                np.broadcast_to(face, shape))  # fmt: skip
        return t, code, face

    def shell_depth_at(self, ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, dy: np.ndarray, ox: np.ndarray,
                       oy: float, oz: np.ndarray) -> np.ndarray:  # fmt: skip
        """:meth:`shell`'s depth at single pixels: rays' inverses and dy (N,) float32, camera x/z (N,) float64.

        The same float32 operations as :meth:`shell` (a camera offset rounded to float32, times the inverse), one
        pixel per element, so each value equals that pixel of :meth:`shell` bit for bit (the visibility probes of
        :mod:`colman.sim.embedded.controller.visibility` rely on it; its tests compare against the region render).
        """
        t_fc = np.where(dy < 0, (0.0 - oy) * iy, (self.wall_height - oy) * iy)
        exits, enters = [], []
        home = np.zeros(len(ox), np.int64)
        for k in reversed(range(len(self.floor_rects))):  # the first rectangle holding the camera, as shell
            x0, z0, x1, z1 = self.floor_rects[k]
            home[(x0 < ox) & (ox < x1) & (z0 < oz) & (oz < z1)] = k
        for x0, z0, x1, z1 in self.floor_rects:
            ax, bx = (x0 - ox).astype(np.float32) * ix, (x1 - ox).astype(np.float32) * ix
            az, bz = (z0 - oz).astype(np.float32) * iz, (z1 - oz).astype(np.float32) * iz
            exits.append(np.minimum(np.maximum(ax, bx), np.maximum(az, bz)))
            enters.append(np.maximum(np.minimum(ax, bx), np.minimum(az, bz)))
        t_wall = np.choose(home, exits)
        for _ in range(len(self.floor_rects) - 1):
            for k in range(len(self.floor_rects)):
                go = (enters[k] <= t_wall + 1e-4) & (exits[k] > t_wall) & (enters[k] <= exits[k]) & (home != k)
                t_wall = np.where(go, exits[k], t_wall)
        return np.minimum(t_fc, t_wall).astype(np.float32)

    # ---- parts ----------------------------------------------------------------------------------------------
    def draw(self, rays: Rays, o: np.ndarray, parts: Parts, rects: np.ndarray, t: np.ndarray, code: np.ndarray,
             face: np.ndarray, offset: int = 0, region: tuple[int, int, int, int] | None = None) -> None:  # fmt: skip
        """Slab-test each part inside its rectangle (clipped to ``region``); keep the nearer hits in the buffers."""
        R0, C0 = (region[0], region[2]) if region else (0, 0)
        ox, oy, oz = float(o[0]), float(o[1]), float(o[2])
        ix_a, iy_a, iz_a = rays.ix, rays.iy, rays.iz
        xr, zr = ix_a.shape[0] > 1, iz_a.shape[0] > 1  # do x / z rays vary by row (pitched camera)?
        xc, zc = ix_a.shape[1] > 1, iz_a.shape[1] > 1
        live = np.flatnonzero(rects[:, 1] > rects[:, 0])
        if not len(live):
            return
        lo, hi, rr = parts.lo[live].tolist(), parts.hi[live].tolist(), rects[live].tolist()
        for n, k in enumerate(live.tolist()):
            r0, r1, c0, c1 = rr[n]
            if region is not None:
                r0, r1 = max(r0, region[0]), min(r1, region[1])
                c0, c1 = max(c0, region[2]), min(c1, region[3])
                if r0 >= r1 or c0 >= c1:
                    continue
            (lx, ly, lz), (hx, hy, hz) = lo[n], hi[n]
            rs, cs = slice(r0, r1), slice(c0, c1)
            ix = ix_a[rs if xr else ALL, cs if xc else ALL]
            iz = iz_a[rs if zr else ALL, cs if zc else ALL]
            iy = iy_a[r0:r1]
            ax, bx = (lx - ox) * ix, (hx - ox) * ix
            az, bz = (lz - oz) * iz, (hz - oz) * iz
            ay, by = (ly - oy) * iy, (hy - oy) * iy
            txn, tzn, tyn = np.minimum(ax, bx), np.minimum(az, bz), np.minimum(ay, by)
            xzn = np.maximum(txn, tzn)
            xzf = np.minimum(np.maximum(ax, bx), np.maximum(az, bz))
            tn = np.maximum(xzn, tyn)
            tf = np.minimum(xzf, np.maximum(ay, by))
            sub_t = t[r0 - R0 : r1 - R0, c0 - C0 : c1 - C0]
            hit = tn <= tf
            hit &= tn > NEAR
            hit &= tn < sub_t
            if not hit.any():
                continue
            np.copyto(sub_t, tn, where=hit)
            np.copyto(code[r0 - R0 : r1 - R0, c0 - C0 : c1 - C0], k + offset, where=hit)
            axis = np.where(tyn >= xzn, 1, np.where(txn >= tzn, 0, 2))
            np.copyto(face[r0 - R0 : r1 - R0, c0 - C0 : c1 - C0], axis, where=hit, casting="unsafe")

    # ---- ids, normals, colours ------------------------------------------------------------------------------
    def shade_pixels(self, rays: Rays, o: np.ndarray, flat: np.ndarray, t: np.ndarray, face: np.ndarray,
                     ids: np.ndarray, plain: bool = False) -> np.ndarray:  # fmt: skip
        """RGB (N, 3) of pixels (flat indices row * W + col) with depth t, face axis and id.

        The same maths as :meth:`shade_frame`, pixel by pixel; ``plain`` as in :func:`shade` (the caller
        knows every id has the PLAIN pattern).
        """
        # gathers by the arrays' take method: np.take's Python wrapper costs as much as a sprite's gather
        fdx, fdy, fdz = rays.flat(self.cam.height, self.cam.width)
        py = float(o[1]) + t * fdy.take(flat)
        # the sign of the ray's component along the face's axis: (d_axis > 0) of shade_frame
        positive = rays.signs(self.cam.height, self.cam.width).take(flat)
        positive >>= face
        positive &= 1
        normal = face * 2
        normal += positive
        pal = self.palette
        if plain:
            return shade(pal.columns, ids, None, normal, None, py, None, t, plain=True)
        px, pz = float(o[0]) + t * fdx.take(flat), float(o[2]) + t * fdz.take(flat)
        return shade(pal.columns, ids, pal.pattern.take(ids), normal, px, py, pz, t)

    def finish(self, rays: Rays, o: np.ndarray, t: np.ndarray, code: np.ndarray, face: np.ndarray, parts: Parts,
               rgb: bool = True) -> View:  # fmt: skip
        lut = np.concatenate([self.shell_ids, parts.ids.astype(np.int16)])
        ids = np.take(lut, code + 4)
        counts = np.bincount(ids.ravel(), minlength=len(self.palette.base))
        image = None
        if rgb:
            image = self.shade_frame(rays, o, t, face, ids)
        return View(ids, t, image, counts)

    def shade_frame(self, rays: Rays, o: np.ndarray, t: np.ndarray, face: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """RGB (H, W, 3) of a whole frame; the same maths as :meth:`shade_pixels`, on broadcast rays."""
        w = self.works.get(t.shape)
        if w is None:
            w = self.works[t.shape] = Work(t.shape)
        # o + t * d (the product first, as the expression evaluates), into reused buffers
        px, py, pz = (np.multiply(t, d, out=w.f32(n)) for d, n in ((rays.dx, "px"), (rays.dy, "py"), (rays.dz, "pz")))
        px += float(o[0])
        py += float(o[1])
        pz += float(o[2])
        # (d_axis > 0): the sign of the ray's component along the face's axis, from bits made once per orientation
        positive = np.right_shift(rays.signs(*t.shape).reshape(t.shape), face, out=w.get("positive", np.int8))
        positive &= 1
        normal = np.multiply(face, 2, out=w.get("normal", np.int8))
        normal += positive
        pal = self.palette
        ids_i = ids.astype(np.intp)
        pattern = np.take(pal.pattern, ids_i, out=w.get("pattern", pal.pattern.dtype), mode="clip")
        return shade(pal.columns, ids_i, pattern, normal, px, py, pz, t, work=w)

    def render(self, o: np.ndarray, yaw: float, horizon: float, parts: Parts, rgb: bool = True) -> View:
        """A full view of ``parts`` from camera position ``o`` (x, y, z)."""
        rays = self.cam.rays(yaw, horizon)
        t, code, face = self.shell(rays, o)
        rects = self.cam.project_boxes(parts.lo, parts.hi, o, yaw, horizon)
        self.draw(rays, o, parts, rects, t, code, face)
        return self.finish(rays, o, t, code, face, parts, rgb)

    def region_ids(self, o: np.ndarray, yaw: float, horizon: float, parts: Parts,
                   region: tuple[int, int, int, int]) -> np.ndarray:  # fmt: skip
        """The id buffer of one screen rectangle only (for 'from where is this object visible')."""
        rays = self.cam.rays(yaw, horizon)
        t, code, face = self.shell(rays, o, region)
        rects = self.cam.project_boxes(parts.lo, parts.hi, o, yaw, horizon)
        r0, r1, c0, c1 = region
        rects[(rects[:, 0] >= r1) | (rects[:, 1] <= r0) | (rects[:, 2] >= c1) | (rects[:, 3] <= c0)] = 0
        self.draw(rays, o, parts, rects, t, code, face, region=region)
        lut = np.concatenate([self.shell_ids, parts.ids.astype(np.int16)])
        return lut[code + 4]


def slab_at(lo: np.ndarray, hi: np.ndarray, ox: np.ndarray, oy: float, oz: np.ndarray, ix: np.ndarray,
            iy: np.ndarray, iz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:meth:`Renderer.draw`'s slab test at single pixels: entry and exit depths (N,) float32 of boxes lo/hi (N, 3)
    float64 (float32 values) from camera x/z (N,) float64, with the same float32 operations as ``draw``."""
    ax, bx = (lo[:, 0] - ox).astype(np.float32) * ix, (hi[:, 0] - ox).astype(np.float32) * ix
    az, bz = (lo[:, 2] - oz).astype(np.float32) * iz, (hi[:, 2] - oz).astype(np.float32) * iz
    ay, by = (lo[:, 1] - oy).astype(np.float32) * iy, (hi[:, 1] - oy).astype(np.float32) * iy
    tn = np.maximum(np.maximum(np.minimum(ax, bx), np.minimum(az, bz)), np.minimum(ay, by))
    tf = np.minimum(np.minimum(np.maximum(ax, bx), np.maximum(az, bz)), np.maximum(ay, by))
    return tn, tf


def render_naive(renderer: Renderer, o: np.ndarray, yaw: float, horizon: float, parts: Parts) -> View:
    """The simple straightforward renderer: every part slab-tested on every pixel, full arrays, no caches.

    Same maths and the same picture as :meth:`Renderer.render` (the tests check that); it exists as the
    baseline of bench/sim.py and as the reference for the caching and compositing paths.
    """
    cam = renderer.cam
    H, W = cam.height, cam.width
    rays = cam.rays(yaw, horizon)
    full = Rays(*(np.ascontiguousarray(np.broadcast_to(a, (H, W))) for a in (rays.dx, rays.dy, rays.dz,
                                                                               rays.ix, rays.iy, rays.iz)),
                rays.fwd, rays.right, rays.up)  # fmt: skip
    t, code, face = renderer.shell(full, o)
    rects = np.tile(np.array([[0, H, 0, W]]), (len(parts), 1))
    renderer.draw(full, o, parts, rects, t, code, face)
    return renderer.finish(full, o, t, code, face, parts)
