"""Pinhole cameras: per-pixel ray directions for a pose, and screen rectangles of boxes.

The field of view is the vertical one, as in Unity/AI2-THOR (``fieldOfView``); for the square frames colman
uses, horizontal and vertical agree. A ray is ``o + t * d`` with ``d = fwd + ndc_x * right + ndc_y * up``;
its forward component is 1, so the ray parameter ``t`` of a hit *is* the depth AI2-THOR reports (distance
to the camera plane, in metres).

Rays are stored broadcastable: with the camera level (horizon 0), ``dx`` and ``dz`` depend only on the
column and ``dy`` only on the row, so they are (1, W) and (H, 1) arrays and every slab test on them costs
O(H + W) until the last step. With a pitched camera ``dx`` and ``dz`` become (H, W); the code is the same.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

NEAR = 0.01  # metres: nothing closer than this is drawn

# corners of a box as bit patterns (x, y, z) and its 12 edges (pairs of corners differing in one bit)
_CORNER_BITS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=bool)
_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])


def _sincos(deg: float) -> tuple[float, float]:
    a = math.radians(deg)
    s, c = math.sin(a), math.cos(a)
    return (0.0 if abs(s) < 1e-12 else s), (0.0 if abs(c) < 1e-12 else c)


def basis(yaw: float, horizon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) world vectors of a camera turned to ``yaw`` and pitched down by ``horizon`` degrees."""
    sa, ca = _sincos(yaw)
    sh, ch = _sincos(horizon)
    fwd = np.array([sa * ch, -sh, ca * ch])
    right = np.array([ca, 0.0, -sa])
    up = np.array([sa * sh, ch, ca * sh])
    return fwd, right, up


@functools.lru_cache(maxsize=1024)
def basis_floats(yaw: float, horizon: float) -> tuple[tuple[float, float, float], ...]:
    """:func:`basis` as Python floats (the same numbers), made once per orientation: the few-box projections'
    cost was mostly building those three small arrays."""
    return tuple(tuple(v.tolist()) for v in basis(yaw, horizon))  # type: ignore[return-value]


def _safe_inv(a: np.ndarray) -> np.ndarray:
    a = np.where(np.abs(a) < 1e-12, 1e-12, a)
    return (1.0 / a).astype(np.float32)


@dataclass(frozen=True)
class Rays:
    """Ray directions of one camera orientation (broadcastable arrays) and their inverses."""

    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    ix: np.ndarray
    iy: np.ndarray
    iz: np.ndarray
    fwd: np.ndarray
    right: np.ndarray
    up: np.ndarray

    def sub(self, a: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """The rows r0:r1 and columns c0:c1 of a broadcastable ray array."""
        return a[(slice(r0, r1) if a.shape[0] > 1 else slice(None)), (slice(c0, c1) if a.shape[1] > 1 else slice(None))]

    def flat(self, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """dx, dy, dz of every pixel as flat (H * W,) arrays (made once per orientation), indexed row * W + col."""
        f = self.__dict__.get("_flat")
        if f is None:
            f = tuple(
                np.ascontiguousarray(np.broadcast_to(a, (height, width))).ravel() for a in (self.dx, self.dy, self.dz)
            )
            self.__dict__["_flat"] = f  # a frozen dataclass: a derived cache, not a field
        return f  # type: ignore[return-value]

    def signs(self, height: int, width: int) -> np.ndarray:
        """Per pixel (flat, int8): bit a set where the ray's component along axis a (0 x, 1 y, 2 z) is > 0."""
        sg = self.__dict__.get("_signs")
        if sg is None:
            dx, dy, dz = self.flat(height, width)
            sg = (dx > 0).astype(np.int8) | ((dy > 0).astype(np.int8) << 1) | ((dz > 0).astype(np.int8) << 2)
            self.__dict__["_signs"] = sg
        return sg

    def full(self, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        shape = (height, width)
        return tuple(np.broadcast_to(a, shape) for a in (self.dx, self.dy, self.dz))  # type: ignore[return-value]


@dataclass(frozen=True)
class Camera:
    """Image size and field of view; makes rays per orientation (cached) and projects boxes."""

    width: int
    height: int
    fov: float = 90.0

    @functools.cached_property
    def key(self) -> tuple[int, int, float]:
        """(width, height, fov): what cache keys hold (hashing a tuple is cheaper than the dataclass's hash)."""
        return (self.width, self.height, self.fov)

    @functools.cached_property
    def tan_v(self) -> float:
        return math.tan(math.radians(self.fov) / 2)

    @functools.cached_property
    def tan_h(self) -> float:
        return self.tan_v * self.width / self.height

    @functools.cached_property
    def ndc(self) -> tuple[np.ndarray, np.ndarray]:
        x = ((np.arange(self.width) + 0.5) / self.width * 2 - 1) * self.tan_h
        y = (1 - (np.arange(self.height) + 0.5) / self.height * 2) * self.tan_v
        return x, y

    def rays(self, yaw: float, horizon: float) -> Rays:
        return _rays(self, round(yaw % 360.0, 6), round(horizon, 6))

    def project_boxes(
        self, lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, yaw: float, horizon: float
    ) -> np.ndarray:
        """Pixel rectangles (M, 4) = (r0, r1, c0, c1), end-exclusive and clipped, of boxes (M, 3) lo/hi.

        Conservative (a pixel of margin); boxes wholly behind the camera or off screen get an empty rectangle.
        Boxes that reach behind the camera are clipped against the near plane first, so they stay tight.
        """
        m = len(lo)
        if m == 0:
            return np.zeros((0, 4), dtype=np.int64)
        if m <= 8:  # for a few boxes plain Python beats numpy's per-call overhead
            few = self._project_level if horizon == 0.0 else self._project_few
            return np.asarray(few(lo.tolist(), hi.tolist(), origin, yaw, horizon), dtype=np.int64)
        return self._project_many(lo, hi, origin, yaw, horizon)

    def _project_many(self, lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, yaw: float, horizon: float
                      ) -> np.ndarray:  # fmt: skip
        fwd, right, up = basis(yaw, horizon)
        mat = np.stack([right, up, fwd], axis=1)  # world offset -> camera (x, y, z)
        corners = np.where(_CORNER_BITS[None], hi[:, None, :], lo[:, None, :]) - origin  # (M, 8, 3)
        cam = corners @ mat  # (M, 8, 3)
        z = cam[..., 2]
        zmin = z.min(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam[..., 0] / z
            v = cam[..., 1] / z
        umin, umax, vmin, vmax = u.min(1), u.max(1), v.min(1), v.max(1)
        front = zmin >= NEAR
        if not front.all():
            umin, umax, vmin, vmax = self._clipped(cam, z, front, umin, umax, vmin, vmax)
        W, H = self.width, self.height
        sx, sy = W / (2 * self.tan_h), H / (2 * self.tan_v)
        c0 = np.floor(umin * sx + (W / 2 - 0.5)) - 1
        c1 = np.floor(umax * sx + (W / 2 - 0.5)) + 2
        r0 = np.floor(-vmax * sy + (H / 2 - 0.5)) - 1
        r1 = np.floor(-vmin * sy + (H / 2 - 0.5)) + 2
        rect = np.stack([r0, r1, c0, c1], axis=1)
        np.clip(rect, 0, [H, H, W, W], out=rect)
        rect = rect.astype(np.int64)
        empty = (rect[:, 0] >= rect[:, 1]) | (rect[:, 2] >= rect[:, 3]) | (z.max(axis=1) < NEAR)
        rect[empty] = 0
        return rect

    def _project_few(self, lo: list, hi: list, origin: np.ndarray, yaw: float, horizon: float) -> list:
        fwd, right, up = basis_floats(yaw, horizon)
        W, H = self.width, self.height
        sx, sy = W / (2 * self.tan_h), H / (2 * self.tan_v)
        ox, oy, oz = float(origin[0]), float(origin[1]), float(origin[2])
        out = []
        f0, f1, f2 = fwd
        for k, ((lx, ly, lz), (hx, hy, hz)) in enumerate(zip(lo, hi, strict=True)):
            pts = [(x, y, z) for x in (lx - ox, hx - ox) for y in (ly - oy, hy - oy) for z in (lz - oz, hz - oz)]
            czs = [x * f0 + y * f1 + z * f2 for x, y, z in pts]
            if max(czs) < NEAR:  # wholly behind the camera
                out.append([0, 0, 0, 0])
                continue
            if min(czs) < NEAR:  # reaches behind the camera: the vectorised path clips it properly
                out.append(
                    self._project_many(np.asarray([lo[k]]), np.asarray([hi[k]]), origin, yaw, horizon)[0].tolist()
                )
                continue
            us = [(x * right[0] + y * right[1] + z * right[2]) / cz for (x, y, z), cz in zip(pts, czs, strict=True)]
            vs = [(x * up[0] + y * up[1] + z * up[2]) / cz for (x, y, z), cz in zip(pts, czs, strict=True)]
            out.append(_pixel_rect(us, vs, sx, sy, W, H))
        return out

    def _project_level(self, lo: list, hi: list, origin: np.ndarray, yaw: float, horizon: float) -> list:
        """:meth:`_project_few` for a level camera: the same sums without the terms that are exactly zero.

        Level, ``up`` is (0, 1, 0) and ``fwd``/``right`` have no y, so a corner's depth and u depend on its
        x/z only and v is y / depth: 4 depths and 4 u per box instead of 8 of each, the same rectangles.
        """
        fwd, right, _ = basis_floats(yaw, horizon)
        f0, f2, r0_, r2 = fwd[0], fwd[2], right[0], right[2]
        W, H = self.width, self.height
        sx, sy = W / (2 * self.tan_h), H / (2 * self.tan_v)
        ox, oy, oz = float(origin[0]), float(origin[1]), float(origin[2])
        out = []
        for (lx, ly, lz), (hx, hy, hz) in zip(lo, hi, strict=True):
            x0, x1, z0, z1 = lx - ox, hx - ox, lz - oz, hz - oz
            xz = ((x0, z0), (x0, z1), (x1, z0), (x1, z1))
            czs = [x * f0 + z * f2 for x, z in xz]
            if max(czs) < NEAR:  # wholly behind the camera
                out.append([0, 0, 0, 0])
                continue
            y0, y1 = ly - oy, hy - oy
            cxs = [x * r0_ + z * r2 for x, z in xz]
            if min(czs) < NEAR:  # reaches behind the camera: clip its 4 vertical faces' x/z edges at the near plane
                us, zs = [], []
                for a, b in ((0, 1), (0, 2), (1, 3), (2, 3)):  # corners differing in one of x, z
                    za, zb = czs[a], czs[b]
                    if za >= NEAR:
                        us.append(cxs[a] / za)
                        zs.append(za)
                    if (za - NEAR) * (zb - NEAR) < 0:
                        t = (NEAR - za) / (zb - za)
                        zq = max(za + t * (zb - za), NEAR)
                        us.append((cxs[a] + t * (cxs[b] - cxs[a])) / zq)
                        zs.append(zq)
                if czs[3] >= NEAR:
                    us.append(cxs[3] / czs[3])
                    zs.append(czs[3])
                vs = [y0 / z for z in zs] + [y1 / z for z in zs]
            else:
                us = [cx / cz for cx, cz in zip(cxs, czs, strict=True)]
                vs = [y0 / cz for cz in czs] + [y1 / cz for cz in czs]
            out.append(_pixel_rect(us, vs, sx, sy, W, H))
        return out

    @staticmethod
    def _clipped(cam, z, front, umin, umax, vmin, vmax):  # noqa: ANN001, ANN205 - internal helper
        """Bounds of the boxes that reach behind the camera, after clipping them at the near plane."""
        umin, umax, vmin, vmax = umin.copy(), umax.copy(), vmin.copy(), vmax.copy()
        idx = np.flatnonzero(~front)
        c = cam[idx]
        zz = z[idx]
        a, b = c[:, _EDGES[:, 0]], c[:, _EDGES[:, 1]]  # (K, 12, 3)
        za, zb = a[..., 2], b[..., 2]
        cross = (za - NEAR) * (zb - NEAR) < 0
        t = np.where(cross, (NEAR - za) / np.where(cross, zb - za, 1.0), 0.0)
        pts = np.concatenate([c, a + t[..., None] * (b - a)], axis=1)  # (K, 20, 3)
        ok = np.concatenate([zz >= NEAR, cross], axis=1)
        zq = np.where(ok, np.maximum(pts[..., 2], NEAR), 1.0)
        u, v = pts[..., 0] / zq, pts[..., 1] / zq
        big = 1e9
        umin[idx], umax[idx] = np.where(ok, u, big).min(1), np.where(ok, u, -big).max(1)
        vmin[idx], vmax[idx] = np.where(ok, v, big).min(1), np.where(ok, v, -big).max(1)
        return umin, umax, vmin, vmax


@functools.lru_cache(maxsize=256)
def _rays(cam: Camera, yaw: float, horizon: float) -> Rays:
    fwd, right, up = basis(yaw, horizon)
    nx, ny = cam.ndc
    cols = nx[None, :]
    rows = ny[:, None]

    def comp(k: int) -> np.ndarray:
        a = fwd[k] + cols * right[k] + rows * up[k]
        if up[k] == 0.0:
            a = a[:1] if a.shape[0] > 1 else a  # depends on the column only
        if right[k] == 0.0:
            a = a[:, :1]  # depends on the row only
        return np.ascontiguousarray(a, dtype=np.float32)

    dx, dy, dz = comp(0), comp(1), comp(2)
    return Rays(dx, dy, dz, _safe_inv(dx), _safe_inv(dy), _safe_inv(dz), fwd, right, up)


def _pixel_rect(us: list[float], vs: list[float], sx: float, sy: float, W: int, H: int) -> list[int]:
    """[r0, r1, c0, c1] covering projected points (u, v) with a one-pixel margin, clipped; all zeros if empty."""
    r0 = max(0, math.floor(-max(vs) * sy + (H / 2 - 0.5)) - 1)
    r1 = min(H, math.floor(-min(vs) * sy + (H / 2 - 0.5)) + 2)
    c0 = max(0, math.floor(min(us) * sx + (W / 2 - 0.5)) - 1)
    c1 = min(W, math.floor(max(us) * sx + (W / 2 - 0.5)) + 2)
    return [r0, r1, c0, c1] if r0 < r1 and c0 < c1 else [0, 0, 0, 0]
