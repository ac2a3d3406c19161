"""Sprites: the pixels of a few boxes (the TV, another agent's body), drawn alone and pasted with a depth test.

A sprite is slab-tested only inside the projected rectangle of its boxes, all boxes at once, with the same
float32 products as :meth:`Renderer.draw <colman.sim.embedded.rendering.render.Renderer.draw>`, so pasting it over a
cached view gives exactly the picture of drawing everything together. :func:`offsets` are the numbers those
products see; controller/world.py keys other agents' sprites by them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from colman.sim.embedded.rendering.buffers import Palette, Parts, View
from colman.sim.embedded.rendering.camera import NEAR, Camera, Rays


class SpriteDrawing:
    """The sprite half of :class:`~colman.sim.embedded.rendering.render.Renderer` (which provides these attributes)."""

    cam: Camera
    palette: Palette

    def sprite_pixels(self, o: np.ndarray, yaw: float, horizon: float, parts: Parts,
                      q: np.ndarray | None = None, plain: bool = False) -> Sprite | None:  # fmt: skip
        """The pixels a few parts cover on an empty screen: (flat pixel index, depth, id, rgb), or None.

        Only the projected rectangle of the parts' bounding box is slab-tested (all parts at once, see
        :meth:`draw_few`), so a sprite costs O(its area). ``q`` = ``offsets(parts, o)`` when the caller has
        it already; ``plain``: every part has the PLAIN pattern (:func:`shade`). Callers cache sprites: the
        TV's per pose for one episode, other agents' by their offsets.
        """
        q = offsets(parts, o) if q is None else q
        lo, hi = q.tolist()
        # the rectangle of the parts' bounding box, as project_boxes gives it for one box (plain Python for a few)
        box_lo, box_hi = [[min(c) for c in zip(*lo, strict=True)]], [[max(c) for c in zip(*hi, strict=True)]]
        project = self.cam._project_level if horizon == 0.0 else self.cam._project_few
        region = project(box_lo, box_hi, _ORIGIN, yaw, horizon)[0]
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
        q = q[:, :, :, None, None]  # (2, P, 3, 1, 1): the lo and hi products of an axis come from one call
        sx = q[:, :, 0] * rays.sub(rays.ix, R0, R1, C0, C1)
        sz = q[:, :, 2] * rays.sub(rays.iz, R0, R1, C0, C1)
        sy = q[:, :, 1] * rays.iy[R0:R1]
        txn, tyn = np.minimum(sx[0], sx[1]), np.minimum(sy[0], sy[1])
        xzn = np.maximum(txn, np.minimum(sz[0], sz[1]))
        xzf = np.minimum(np.maximum(sx[0], sx[1]), np.maximum(sz[0], sz[1]))
        tn = np.maximum(xzn, tyn)
        ok = tn <= np.minimum(xzf, np.maximum(sy[0], sy[1]))
        ok &= tn > NEAR
        tm = np.where(ok, tn, np.float32(np.inf))  # (P, h, w): depth of each part's valid hits
        best, k = tm[0], None
        for p in range(1, len(tm)):  # strictly nearer replaces: ties stay with the earlier part (beats an argmin)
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
        flat = rr * (self.cam.width - w)
        flat += idx
        flat += R0 * self.cam.width + C0
        return flat, t, axis, kk

    def paste(self, base: View, sprites: list[Sprite], rgb: bool = False) -> tuple[View, list[tuple]]:
        """``base`` with sprites drawn where they are nearer (in list order); also returns what to paste into RGB.

        Pixel counts are updated by the pixels that changed rather than recounted over the whole frame; the
        buffers are copied only once a sprite shows (one hidden behind a wall costs its depth test only).
        """
        flat_d, flat_i = base.depth.reshape(-1), base.ids.reshape(-1)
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
                depth, ids = base.depth.copy(), base.ids.copy()
                flat_d, flat_i = depth.reshape(-1), ids.reshape(-1)
                if n == len(base.counts):
                    counts = base.counts.copy()
                else:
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
