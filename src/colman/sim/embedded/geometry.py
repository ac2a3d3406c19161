"""Plane geometry of the embedded rooms: footprints, the 0.25 m grid, free cells and their connectivity.

Everything here is a pure function of numbers, so it is tested directly. Coordinates follow AI2-THOR:
``x`` to the right, ``y`` up, ``z`` forward; a yaw of 0 degrees faces +z and 90 degrees faces +x.
A footprint (``Rect``) is ``(x0, z0, x1, z1)`` with ``x0 <= x1`` and ``z0 <= z1``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence

import numpy as np

Rect = tuple[float, float, float, float]
Box = tuple[float, float, float, float, float, float]  # x0, y0, z0, x1, y1, z1

#: Radius (m) of the disc an agent needs free of walls and furniture (AI2-THOR's agent capsule radius).
AGENT_RADIUS = 0.2
#: Two agents block each other when their centres are closer than this (m): on the 0.25 m grid, the same cell.
AGENT_BLOCK_DISTANCE = 0.22


def yaw_vectors(yaw_deg: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(forward, right) unit vectors in (x, z) for a yaw in degrees (0 faces +z, 90 faces +x)."""
    a = math.radians(yaw_deg)
    s, c = math.sin(a), math.cos(a)
    # snap the tiny residues of sin/cos at multiples of 90 degrees to exact zeros, so grid moves stay on the grid
    s, c = (0.0 if abs(s) < 1e-12 else s), (0.0 if abs(c) < 1e-12 else c)
    return (s, c), (c, -s)


def local_to_world(box: Box, cx: float, cz: float, yaw: float, base_y: float = 0.0) -> Box:
    """A box in an object's local frame (front = +z, width along x) placed at (cx, base_y, cz) turned to ``yaw``.

    Only multiples of 90 degrees keep boxes axis-aligned; the layout uses nothing else.
    """
    x0, y0, z0, x1, y1, z1 = box
    (fx, fz), (rx, rz) = yaw_vectors(yaw)
    xs, zs = [], []
    for lx in (x0, x1):
        for lz in (z0, z1):
            xs.append(cx + lx * rx + lz * fx)
            zs.append(cz + lx * rz + lz * fz)
    return (
        round(min(xs), 4),
        round(base_y + y0, 4),
        round(min(zs), 4),
        round(max(xs), 4),
        round(base_y + y1, 4),
        round(max(zs), 4),
    )


def union_box(boxes: Iterable[Box]) -> Box:
    """The axis-aligned bounding box of several boxes."""
    arr = np.asarray(list(boxes), dtype=float)
    return (*arr[:, :3].min(axis=0).tolist(), *arr[:, 3:].max(axis=0).tolist())  # type: ignore[return-value]


def footprint(box: Box) -> Rect:
    return (box[0], box[2], box[3], box[5])


def rects_overlap(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    """True when the rectangles overlap or come closer than ``gap``."""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def rect_inside(inner: Rect, outer: Rect, margin: float = 0.0) -> bool:
    return (
        inner[0] >= outer[0] + margin - 1e-9
        and inner[1] >= outer[1] + margin - 1e-9
        and inner[2] <= outer[2] - margin + 1e-9
        and inner[3] <= outer[3] - margin + 1e-9
    )


def point_rect_distance(px: np.ndarray, pz: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Euclidean distance from points (K,) to rectangles (N, 4): a (K, N) array, 0 inside a rectangle."""
    px = np.asarray(px, dtype=float)[:, None]
    pz = np.asarray(pz, dtype=float)[:, None]
    r = np.asarray(rects, dtype=float).reshape(-1, 4)
    dx = np.maximum(np.maximum(r[None, :, 0] - px, 0.0), px - r[None, :, 2])
    dz = np.maximum(np.maximum(r[None, :, 1] - pz, 0.0), pz - r[None, :, 3])
    return np.hypot(dx, dz)


def point_segment_distance(px: np.ndarray, pz: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Distance from points (K,) to segments (N, 4) = (xa, za, xb, zb): a (K, N) array."""
    px = np.asarray(px, dtype=float)[:, None]
    pz = np.asarray(pz, dtype=float)[:, None]
    s = np.asarray(segs, dtype=float).reshape(-1, 4)
    ax, az, bx, bz = (s[None, :, i] for i in range(4))
    vx, vz = bx - ax, bz - az
    length2 = np.maximum(vx * vx + vz * vz, 1e-12)
    u = np.clip(((px - ax) * vx + (pz - az) * vz) / length2, 0.0, 1.0)
    return np.hypot(px - (ax + u * vx), pz - (az + u * vz))


def outline_segments(outline: Sequence[tuple[float, float]]) -> np.ndarray:
    """Wall segments (N, 4) of a closed outline polygon."""
    pts = list(outline)
    return np.asarray([(*pts[i], *pts[(i + 1) % len(pts)]) for i in range(len(pts))], dtype=float)


def inside_floor(px: np.ndarray, pz: np.ndarray, floor_rects: np.ndarray) -> np.ndarray:
    """Points strictly inside the union of the floor rectangles."""
    px = np.asarray(px, dtype=float)[:, None]
    pz = np.asarray(pz, dtype=float)[:, None]
    r = np.asarray(floor_rects, dtype=float).reshape(-1, 4)
    inside = (px > r[None, :, 0]) & (px < r[None, :, 2]) & (pz > r[None, :, 1]) & (pz < r[None, :, 3])
    return inside.any(axis=1)


def free_points(
    px: np.ndarray,
    pz: np.ndarray,
    floor_rects: np.ndarray,
    walls: np.ndarray,
    obstacles: np.ndarray,
    radius: float = AGENT_RADIUS,
) -> np.ndarray:
    """Where an agent of ``radius`` can stand: inside the room, at least ``radius`` from every wall and footprint."""
    px = np.atleast_1d(np.asarray(px, dtype=float))
    pz = np.atleast_1d(np.asarray(pz, dtype=float))
    ok = inside_floor(px, pz, floor_rects)
    ok &= point_segment_distance(px, pz, walls).min(axis=1) >= radius - 1e-9
    if len(obstacles):
        ok &= point_rect_distance(px, pz, obstacles).min(axis=1) >= radius - 1e-9
    return ok


def grid_cells(floor_rects: np.ndarray, grid: float) -> np.ndarray:
    """Integer grid cells (K, 2) = (i, j) whose points (i*grid, j*grid) lie inside the floor rectangles."""
    r = np.asarray(floor_rects, dtype=float).reshape(-1, 4)
    i0, i1 = math.floor(r[:, 0].min() / grid), math.ceil(r[:, 2].max() / grid)
    j0, j1 = math.floor(r[:, 1].min() / grid), math.ceil(r[:, 3].max() / grid)
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    cells = np.stack([ii.ravel(), jj.ravel()], axis=1)
    keep = inside_floor(cells[:, 0] * grid, cells[:, 1] * grid, r)
    return cells[keep]


def components(cells: Iterable[tuple[int, int]]) -> list[set[tuple[int, int]]]:
    """4-connected components of a set of grid cells, largest first (ties broken by the smallest cell)."""
    todo = set(cells)
    out: list[set[tuple[int, int]]] = []
    while todo:
        start = min(todo)
        todo.discard(start)
        comp = {start}
        queue = deque([start])
        while queue:
            i, j = queue.popleft()
            for n in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if n in todo:
                    todo.discard(n)
                    comp.add(n)
                    queue.append(n)
        out.append(comp)
    out.sort(key=lambda c: (-len(c), min(c)))
    return out


def free_cells(
    floor_rects: np.ndarray, walls: np.ndarray, obstacles: np.ndarray, grid: float, radius: float = AGENT_RADIUS
) -> set[tuple[int, int]]:
    """All grid cells an agent can stand on (not necessarily connected)."""
    cells = grid_cells(floor_rects, grid)
    if not len(cells):
        return set()
    ok = free_points(cells[:, 0] * grid, cells[:, 1] * grid, floor_rects, walls, obstacles, radius)
    return {(int(i), int(j)) for i, j in cells[ok]}
