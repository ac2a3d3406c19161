"""Ray casting of the room shell and of axis-aligned boxes with numpy; frames, depth and instance ids.

A view is drawn in two steps. The *shell* (floor, ceiling and walls of the possibly L-shaped room) is
solved analytically for every pixel: the floor/ceiling hit depends only on the row, the wall hit (exit of the
union of floor rectangles) only on the column when the camera is level. Then every *part* (a box of an
object, of the door, or of another agent's body) is slab-tested only inside its projected screen rectangle
and kept where it is nearer than what is already there (a z-buffer). Ids, depth and colours come out of one
final pass that finds each pixel's face normal and shades it (:mod:`colman.sim.embedded.shading`).

:class:`Renderer` also *composites*: it takes a cached view of the static parts and adds a few moving parts
(the TV, the other agents) by testing only their rectangles against the cached depth.
:func:`render_naive` is the simple straightforward renderer (every part tested on every pixel, nothing
cached) that the benchmark compares against and the tests use as the reference picture.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from colman.sim.embedded.camera import NEAR, Camera, Rays
from colman.sim.embedded.shading import shade

# shell codes in the part buffer (parts are >= 0)
WALL_Z, WALL_X, CEIL, FLOOR = -4, -3, -2, -1
ALL = slice(None)
# ids of the structure in the id buffer
ID_WALL, ID_CEIL, ID_DOOR = 0, 1, 2


@dataclass(frozen=True)
class Parts:
    """Boxes to draw: lo/hi corners (P, 3) float32 and the id (P,) each one paints."""

    lo: np.ndarray
    hi: np.ndarray
    ids: np.ndarray

    @staticmethod
    def empty() -> Parts:
        return Parts(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), np.zeros(0, np.int16))

    @staticmethod
    def concat(items: list[Parts]) -> Parts:
        items = [p for p in items if len(p.ids)]
        if not items:
            return Parts.empty()
        return Parts(np.concatenate([p.lo for p in items]), np.concatenate([p.hi for p in items]),
                     np.concatenate([p.ids for p in items]))  # fmt: skip

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Palette:
    """Per-id base colours (N, 3) float32 and pattern codes (N,)."""

    base: np.ndarray
    pattern: np.ndarray


@dataclass
class View:
    """One rendered view: ids (H, W) int16, depth (H, W) float32 metres, rgb (H, W, 3) uint8 (or None)."""

    ids: np.ndarray
    depth: np.ndarray
    rgb: np.ndarray | None
    counts: np.ndarray  # pixels per id
    memo: dict = field(default_factory=dict)  # things derived from this view (object counts, metadata lists)

    @property
    def nbytes(self) -> int:
        return (
            self.ids.nbytes + self.depth.nbytes + (self.rgb.nbytes if self.rgb is not None else 0) + self.counts.nbytes
        )


def _pick(a: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Values of a broadcastable ray array at pixel coordinates."""
    v = a[rows if a.shape[0] > 1 else 0, cols if a.shape[1] > 1 else 0]
    return v if np.ndim(v) else np.full(rows.shape, v, dtype=a.dtype)


class Renderer:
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
        self.sprites: dict[tuple, tuple | None] = {}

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
    def shade_pixels(self, rays: Rays, o: np.ndarray, rows: np.ndarray, cols: np.ndarray, t: np.ndarray,
                     face: np.ndarray, ids: np.ndarray) -> np.ndarray:  # fmt: skip
        """RGB (N, 3) of pixels (rows, cols) with depth t, face axis and id."""
        dx, dy, dz = (_pick(a, rows, cols) for a in (rays.dx, rays.dy, rays.dz))
        px, py, pz = float(o[0]) + t * dx, float(o[1]) + t * dy, float(o[2]) + t * dz
        d_axis = np.where(face == 0, dx, np.where(face == 1, dy, dz))
        normal = face * 2 + (d_axis > 0)
        pal = self.palette
        return shade(np.take(pal.base, ids, axis=0), np.take(pal.pattern, ids), normal, px, py, pz, t)

    def finish(self, rays: Rays, o: np.ndarray, t: np.ndarray, code: np.ndarray, face: np.ndarray, parts: Parts,
               rgb: bool = True) -> View:  # fmt: skip
        lut = np.concatenate([self.shell_ids, parts.ids.astype(np.int16)])
        ids = lut[code + 4]
        counts = np.bincount(ids.ravel(), minlength=len(self.palette.base))
        image = None
        if rgb:
            image = self.shade_frame(rays, o, t, face, ids)
        return View(ids, t, image, counts)

    def shade_frame(self, rays: Rays, o: np.ndarray, t: np.ndarray, face: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """RGB (H, W, 3) of a whole frame; the same maths as :meth:`shade_pixels`, on broadcast rays."""
        px, py, pz = float(o[0]) + t * rays.dx, float(o[1]) + t * rays.dy, float(o[2]) + t * rays.dz
        d_axis = np.where(face == 0, rays.dx, np.where(face == 1, rays.dy, rays.dz))
        normal = face * 2 + (d_axis > 0)
        pal = self.palette
        return shade(np.take(pal.base, ids, axis=0), np.take(pal.pattern, ids), normal, px, py, pz, t)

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

    # ---- moving parts over a cached static view -------------------------------------------------------------
    def composite(self, static: View, o: np.ndarray, yaw: float, horizon: float, moving: Parts, rgb: bool
                  ) -> tuple[View, tuple | None]:  # fmt: skip
        """The static view with ``moving`` parts drawn over it (copies only when something moving is in view)."""
        if not len(moving):
            return static, None
        rects = self.cam.project_boxes(moving.lo, moving.hi, o, yaw, horizon)
        if not (rects[:, 1] > rects[:, 0]).any():
            return static, None
        rays = self.cam.rays(yaw, horizon)
        t = static.depth.copy()
        code = np.full(t.shape, -1, dtype=np.int32)
        face = np.zeros(t.shape, dtype=np.int8)
        self.draw(rays, o, moving, rects, t, code, face)
        rows, cols = np.nonzero(code >= 0)
        if not len(rows):
            return static, None
        ids = static.ids.copy()
        k = code[rows, cols]
        ids[rows, cols] = moving.ids[k]
        counts = np.bincount(ids.ravel(), minlength=len(self.palette.base))
        view = View(ids, t, None, counts)
        hits = (rays, rows, cols, t[rows, cols], face[rows, cols], moving.ids[k])
        if rgb and static.rgb is not None:
            self.add_rgb(view, static, o, hits)
        return view, hits

    def add_rgb(self, view: View, static: View, o: np.ndarray, hits: tuple) -> None:
        rays, rows, cols, t, face, ids = hits
        image = static.rgb.copy()  # type: ignore[union-attr]
        image[rows, cols] = self.shade_pixels(rays, o, rows, cols, t, face, ids)
        view.rgb = image

    # ---- other agents: cached sprites pasted with a depth test --------------------------------------------
    def sprite(self, key: tuple, o: np.ndarray, yaw: float, horizon: float, make_parts: Callable[[], Parts],
               cache: dict | None = None) -> tuple | None:  # fmt: skip
        """Pixels (rows, cols, depth, ids, rgb) a few parts cover on an empty screen; cached under ``key``.

        An agent's body looks the same from the same relative pose (its colours have no texture), so the key
        is the relative pose and a sprite is reused wherever the pair of agents stands.
        """
        cache = self.sprites if cache is None else cache
        hit = cache.get(key, False)
        if hit is not False:
            return hit  # type: ignore[return-value]
        parts = make_parts()
        rects = self.cam.project_boxes(parts.lo, parts.hi, o, yaw, horizon)
        live = rects[:, 1] > rects[:, 0]
        out = None
        if live.any():
            r = rects[live]
            region = (int(r[:, 0].min()), int(r[:, 1].max()), int(r[:, 2].min()), int(r[:, 3].max()))
            h, w = region[1] - region[0], region[3] - region[2]
            t = np.full((h, w), np.inf, dtype=np.float32)
            code = np.full((h, w), -1, dtype=np.int32)
            face = np.zeros((h, w), dtype=np.int8)
            rays = self.cam.rays(yaw, horizon)
            self.draw(rays, o, parts, rects, t, code, face, region=region)
            rr, cc = np.nonzero(code >= 0)
            if len(rr):
                k = code[rr, cc]
                rows, cols = rr + region[0], cc + region[2]
                ids = parts.ids[k]
                rgb = self.shade_pixels(rays, o, rows, cols, t[rr, cc], face[rr, cc], ids)
                out = (rows, cols, t[rr, cc], ids, rgb)
        if len(cache) > 50_000:
            cache.clear()
        cache[key] = out
        return out

    def paste(self, base: View, sprites: list[tuple], rgb: bool = False) -> tuple[View, list[tuple]]:
        """``base`` with sprites drawn where they are nearer; returns the view and what to paste into its RGB."""
        depth, ids = base.depth.copy(), base.ids.copy()
        drawn = []
        for rows, cols, t, sid, colours in sprites:
            m = t < depth[rows, cols]
            if not m.any():
                continue
            rr, cc = rows[m], cols[m]
            depth[rr, cc] = t[m]
            ids[rr, cc] = sid[m]
            drawn.append((rr, cc, colours[m]))
        if not drawn:
            return base, []
        counts = np.bincount(ids.ravel(), minlength=len(self.palette.base))
        image = None
        if rgb and base.rgb is not None:
            image = base.rgb.copy()
            for rr, cc, col in drawn:
                image[rr, cc] = col
        return View(ids, depth, image, counts), drawn


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _grid(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    g = _GRIDS.get((H, W))
    if g is None:
        g = _GRIDS[(H, W)] = np.divmod(np.arange(H * W), W)
    return g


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
