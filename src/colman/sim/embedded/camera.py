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
        fwd, right, up = basis(yaw, horizon)
        corners = np.where(_CORNER_BITS[None], hi[:, None, :], lo[:, None, :]) - origin  # (M, 8, 3)
        cam = np.stack([corners @ right, corners @ up, corners @ fwd], axis=-1)  # (M, 8, [x, y, z])
        z = cam[..., 2]
        a, b = cam[:, _EDGES[:, 0]], cam[:, _EDGES[:, 1]]  # (M, 12, 3)
        za, zb = a[..., 2], b[..., 2]
        cross = (za - NEAR) * (zb - NEAR) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(cross, (NEAR - za) / np.where(cross, zb - za, 1.0), 0.0)
        edge_pts = a + t[..., None] * (b - a)
        pts = np.concatenate([cam, edge_pts], axis=1)  # (M, 20, 3)
        ok = np.concatenate([z >= NEAR, cross], axis=1)
        zz = np.where(ok, np.maximum(pts[..., 2], NEAR), 1.0)
        u = pts[..., 0] / zz / self.tan_h
        v = pts[..., 1] / zz / self.tan_v
        big = 1e9
        umin, umax = np.where(ok, u, big).min(1), np.where(ok, u, -big).max(1)
        vmin, vmax = np.where(ok, v, big).min(1), np.where(ok, v, -big).max(1)
        W, H = self.width, self.height
        c0 = np.floor((umin + 1) / 2 * W - 0.5) - 1
        c1 = np.floor((umax + 1) / 2 * W - 0.5) + 2
        r0 = np.floor((1 - vmax) / 2 * H - 0.5) - 1
        r1 = np.floor((1 - vmin) / 2 * H - 0.5) + 2
        rect = np.stack([np.clip(r0, 0, H), np.clip(r1, 0, H), np.clip(c0, 0, W), np.clip(c1, 0, W)], axis=1)
        rect = rect.astype(np.int64)
        empty = ~ok.any(axis=1) | (rect[:, 0] >= rect[:, 1]) | (rect[:, 2] >= rect[:, 3])
        rect[empty] = 0
        return rect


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
