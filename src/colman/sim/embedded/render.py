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

import functools
from dataclasses import dataclass, field
from typing import NamedTuple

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

    @functools.cached_property
    def columns(self) -> np.ndarray:
        """The base colours by channel, (3, N) contiguous (what :func:`shade` gathers from)."""
        return np.ascontiguousarray(self.base.T)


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
    def shade_pixels(self, rays: Rays, o: np.ndarray, flat: np.ndarray, t: np.ndarray, face: np.ndarray,
                     ids: np.ndarray, plain: bool = False) -> np.ndarray:  # fmt: skip
        """RGB (N, 3) of pixels (flat indices row * W + col) with depth t, face axis and id.

        The same maths as :meth:`shade_frame`, pixel by pixel; ``plain`` as in :func:`shade` (the caller
        knows every id has the PLAIN pattern).
        """
        fdx, fdy, fdz = rays.flat(self.cam.height, self.cam.width)
        dy = np.take(fdy, flat)
        py = float(o[1]) + t * dy
        # the sign of the ray's component along the face's axis: (d_axis > 0) of shade_frame
        positive = (np.take(rays.signs(self.cam.height, self.cam.width), flat) >> face) & 1
        normal = face * 2 + positive
        pal = self.palette
        if plain:
            return shade(pal.columns, ids, None, normal, None, py, None, t, plain=True)
        dx, dz = np.take(fdx, flat), np.take(fdz, flat)
        px, pz = float(o[0]) + t * dx, float(o[2]) + t * dz
        return shade(pal.columns, ids, np.take(pal.pattern, ids), normal, px, py, pz, t)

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
        px, py, pz = float(o[0]) + t * rays.dx, float(o[1]) + t * rays.dy, float(o[2]) + t * rays.dz
        # (d_axis > 0): the sign of the ray's component along the face's axis, from bits made once per orientation
        normal = face * 2 + ((rays.signs(*t.shape).reshape(t.shape) >> face) & 1)
        pal = self.palette
        return shade(pal.columns, ids, np.take(pal.pattern, ids), normal, px, py, pz, t)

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

    # ---- moving parts and other agents: sprites pasted over a cached view with a depth test ---------------
    def sprite_pixels(self, o: np.ndarray, yaw: float, horizon: float, parts: Parts,
                      q: np.ndarray | None = None, plain: bool = False) -> Sprite | None:  # fmt: skip
        """The pixels a few parts cover on an empty screen: (flat pixel index, depth, id, rgb), or None.

        Only the projected rectangle of the parts' bounding box is slab-tested (all parts at once, see
        :meth:`draw_few`), so a sprite costs O(its area). ``q`` = ``offsets(parts, o)`` when the caller has
        it already; ``plain``: every part has the PLAIN pattern (:func:`shade`). Callers cache sprites: the
        TV's per pose for one episode, other agents' by their offsets.
        """
        q = offsets(parts, o) if q is None else q
        region = self.cam.project_boxes(q[0].min(axis=0, keepdims=True), q[1].max(axis=0, keepdims=True), _ORIGIN,
                                        yaw, horizon)[0].tolist()  # fmt: skip
        if region[1] <= region[0]:
            return None
        rays = self.cam.rays(yaw, horizon)
        hit = self.draw_few(rays, q, region)
        if hit is None:
            return None
        flat, depth, face, k = hit
        ids = parts.ids[k]
        rgb = self.shade_pixels(rays, o, flat, depth, face, ids, plain)
        return Sprite(flat, depth, ids, rgb)

    def draw_few(self, rays: Rays, q: np.ndarray, region: list[int]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:  # fmt: skip
        """What :meth:`draw` gives on an empty (infinitely far) buffer, for a few parts at once.

        ``q`` (2, P, 3) are the parts' lo/hi corners minus the camera position as float32 (:func:`offsets`),
        which is all of the geometry that :meth:`draw`'s float32 products see. Every part is slab-tested
        over ``region`` (r0, r1, c0, c1), a conservative rectangle of them all (as :meth:`draw` relies on
        each part's own rectangle being conservative, a part has no hits outside it), with those same
        products, in one set of (P, h, w) array operations instead of P sets (a sprite's cost is numpy's
        per-call overhead, not arithmetic); then parts replace what is there only where strictly nearer, in
        order, which is the sequential z-buffer's rule, so the result is bit-identical. Returns (flat pixel
        indices, depth, face axis, part index) of the covered pixels, or None.
        """
        R0, R1, C0, C1 = region
        w = C1 - C0
        q = q[:, :, :, None, None]
        ix = rays.sub(rays.ix, R0, R1, C0, C1)
        iz = rays.sub(rays.iz, R0, R1, C0, C1)
        iy = rays.iy[R0:R1]
        ax, bx, az, bz = q[0, :, 0] * ix, q[1, :, 0] * ix, q[0, :, 2] * iz, q[1, :, 2] * iz
        ay, by = q[0, :, 1] * iy, q[1, :, 1] * iy
        txn, tyn = np.minimum(ax, bx), np.minimum(ay, by)
        xzn = np.maximum(txn, np.minimum(az, bz))
        xzf = np.minimum(np.maximum(ax, bx), np.maximum(az, bz))
        tn = np.maximum(xzn, tyn)
        ok = tn <= np.minimum(xzf, np.maximum(ay, by))
        ok &= tn > NEAR
        tm = np.where(ok, tn, np.float32(np.inf))  # (P, h, w): depth of each part's valid hits
        best, k = tm[0], None
        for p in range(1, len(tm)):  # strictly nearer replaces: ties stay with the earlier part
            nearer = tm[p] < best
            best = np.where(nearer, tm[p], best)
            k = np.where(nearer, p, 0 if k is None else k)
        idx = np.flatnonzero(best < np.inf)
        if not len(idx):
            return None
        rr, cc = np.divmod(idx, w)
        kk = np.zeros(len(idx), dtype=np.intp) if k is None else k.ravel()[idx]
        t = best.ravel()[idx]
        # the face the ray entered by: y if the y slab was last to open (tn == tyn, i.e. tyn >= xzn), else x if
        # the x slab was (xzn == txn, i.e. txn >= tzn), else z; the same test as draw(), on the winners only
        ty = tyn[kk, rr if tyn.shape[1] > 1 else 0, cc if tyn.shape[2] > 1 else 0]
        tx = txn[kk, rr if txn.shape[1] > 1 else 0, cc if txn.shape[2] > 1 else 0]
        axis = np.where(t == ty, 1, np.where(t == tx, 0, 2)).astype(np.int8)
        flat = (rr + R0) * self.cam.width + (cc + C0)
        return flat, t, axis, kk

    def paste(self, base: View, sprites: list[Sprite], rgb: bool = False) -> tuple[View, list[tuple]]:
        """``base`` with sprites drawn where they are nearer (in list order); also returns what to paste into RGB.

        Pixel counts are updated by the pixels that changed rather than recounted over the whole frame.
        """
        depth, ids = base.depth.copy(), base.ids.copy()
        flat_d, flat_i = depth.reshape(-1), ids.reshape(-1)
        n = max(len(self.palette.base), len(base.counts))  # a cached view may predate objects created since
        counts = None
        drawn = []
        for sp in sprites:
            m = sp.depth < flat_d[sp.flat]
            if not m.any():
                continue
            if m.all():
                ff, tt, ss, col = sp.flat, sp.depth, sp.ids, sp.rgb
            else:
                ff, tt, ss, col = sp.flat[m], sp.depth[m], sp.ids[m], sp.rgb[m]
            if counts is None:
                counts = np.zeros(n, dtype=base.counts.dtype)
                counts[: len(base.counts)] = base.counts
            counts -= np.bincount(flat_i[ff], minlength=n)
            counts += np.bincount(ss, minlength=n)
            flat_d[ff] = tt
            flat_i[ff] = ss
            drawn.append((ff, col))
        if counts is None:
            return base, []
        image = None
        if rgb and base.rgb is not None:
            image = base.rgb.copy()
            flat_rgb = image.reshape(-1, 3)
            for ff, col in drawn:
                flat_rgb[ff] = col
        return View(ids, depth, image, counts), drawn


_ORIGIN = np.zeros(3)


def offsets(parts: Parts, o: np.ndarray) -> np.ndarray:
    """(2, P, 3) float32: the parts' lo and hi corners minus the camera position ``o``.

    The difference is taken in double precision and rounded to float32, which is what :meth:`Renderer.draw`
    does (``(lx - ox) * ix`` with a Python float and a float32 array), so these are exactly the numbers its
    slab tests multiply: two sets of parts with equal offsets are drawn identically from equal orientations.
    """
    return (np.stack([parts.lo, parts.hi]).astype(np.float64) - o).astype(np.float32)


class Sprite(NamedTuple):
    """Pixels of a few parts: flat pixel indices (row * W + col), depth, buffer id and RGB of each."""

    flat: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    rgb: np.ndarray

    @property
    def nbytes(self) -> int:
        return self.flat.nbytes + self.depth.nbytes + self.ids.nbytes + self.rgb.nbytes + 200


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
