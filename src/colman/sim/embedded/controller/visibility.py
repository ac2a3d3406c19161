"""``GetPositionsObjectVisibleFrom`` of the embedded controller: the poses from which an object is visible.

The rule (:func:`visible_poses_reference`, the plain algorithm): for every reachable cell within
``visibilityDistance`` of the object's footprint, every horizon and every rotation, project the object's boxes,
draw the id buffer of their screen rectangle (:meth:`Renderer.region_ids`) with the boxes near the line of sight,
and keep the pose when some pixel shows the object.

:func:`visible_poses` gives exactly the same list for less (bench/visible_from.py times the two on the real task's
placements) by proving most answers on a few pixels for all poses at once, and drawing the region (the reference's
own code) only for the poses it cannot prove:

1. every box near each cell is projected for every rotation in one float64 pass (:func:`_screen`). Its rectangle
   differs from the camera's only by rounding, so by at most one pixel a side (the camera's rectangles carry a
   one-pixel margin): grown by a pixel it holds the camera's, shrunk by two it lies inside it. Boxes that reach
   within a micrometre of the near plane are treated as covering any pixel;
2. a pose whose object boxes are all surely off screen (rectangle grown by a pixel off screen, wholly behind the
   near plane, or wholly beyond one side of the view) has no live rectangle in the reference either: it is
   skipped, as the reference skips it;
3. probe pixels are spread over each object box's rectangle shrunk by two pixels (so they lie inside the
   rectangle the reference draws that box in, and inside its region). At a probe the shell depth and the box's
   slab hit are computed with the renderer's own float32 arithmetic (:meth:`Renderer.shell_depth_at`,
   :func:`slab_at`): elementwise, so equal bit for bit to the region's pixel. The object shows there when its box
   is hit in front of the shell and no other near box whose grown rectangle meets the pose's probes is hit at
   the same depth or nearer (every box the reference could draw there is among those; testing them without
   their rectangle only adds boxes, ties count as hidden): then the z-buffer's nearest part is the object's;
4. a pose that no probe proves visible is drawn as the reference draws it.
"""

from __future__ import annotations

import math

import numpy as np

from colman.sim.embedded.controller.state import ControllerState
from colman.sim.embedded.controller.world import CAMERA_HEIGHT
from colman.sim.embedded.rendering.buffers import Parts
from colman.sim.embedded.rendering.camera import _CORNER_BITS, NEAR, Camera, basis_floats
from colman.sim.embedded.rendering.render import slab_at

PROBES = 4  # probe rows and columns per object box and pose (up to 16 pixels)
_FLAT = 1e-6  # metres: a box reaching the near plane by less is taken to cover the whole screen


def _cells(c: ControllerState, fp: tuple[float, ...]) -> list[tuple[float, float]]:
    """Positions (x, z) of the reachable cells within visibilityDistance of the footprint, in the reference's order."""
    g, far, out = c.grid, c.settings["visibilityDistance"], []
    for ci, cj in c.reachable_cells():
        x, z = ci * g, cj * g
        dx, dz = max(fp[0] - x, 0.0, x - fp[2]), max(fp[1] - z, 0.0, z - fp[3])
        if math.hypot(dx, dz) <= far:
            out.append((x, z))
    return out


def _near(parts: Parts, x: float, z: float, fp: tuple[float, ...]) -> np.ndarray:
    """The boxes that can hide the object from (x, z): those meeting the box spanning both."""
    bx0, bx1, bz0, bz1 = min(x, fp[0]), max(x, fp[2]), min(z, fp[1]), max(z, fp[3])
    lo, hi = parts.lo, parts.hi
    return (lo[:, 0] <= bx1) & (hi[:, 0] >= bx0) & (lo[:, 2] <= bz1) & (hi[:, 2] >= bz0)


def _pose_visible(c: ControllerState, eye: np.ndarray, yw: float, h: float, mine: np.ndarray, sub: Parts,
                  oid: int) -> bool:  # fmt: skip
    """The reference's test of one pose: the id buffer of the object's screen rectangle shows the object."""
    rects = c.camera.project_boxes(mine[:, :3], mine[:, 3:], eye, yw, h)
    live = rects[:, 1] > rects[:, 0]
    if not live.any():
        return False
    r = rects[live]
    region = (int(r[:, 0].min()), int(r[:, 1].max()), int(r[:, 2].min()), int(r[:, 3].max()))
    return bool((c.renderer.region_ids(eye, yw, h, sub, region) == oid).any())


def _setup(c: ControllerState, i: int, horizons: list[float]) -> tuple:
    obj = c.table.objects[i]
    step = c.settings["rotateStepDegrees"]
    yaws = [round(k * step, 6) for k in range(int(round(360.0 / step)))]
    views = [(h, yw) for h in horizons for yw in yaws]  # the reference's loop order
    mine = np.asarray(obj.parts, dtype=np.float32).reshape(-1, 6)
    everything = Parts.concat([c.table.static_parts, c.table.moving_parts])
    return obj.footprint, int(c.table.ids[i]), views, mine, everything


def _pose(x: float, z: float, h: float, yw: float) -> dict:
    return {"x": x, "y": 0.9, "z": z, "rotation": yw, "horizon": h}


def visible_poses_reference(c: ControllerState, i: int, horizons: list[float]) -> list[dict]:
    """The plain algorithm (every pose's region drawn): what :func:`visible_poses` must equal."""
    fp, oid, views, mine, everything = _setup(c, i, horizons)
    out = []
    for x, z in _cells(c, fp):
        near = _near(everything, x, z, fp)
        sub = Parts(everything.lo[near], everything.hi[near], everything.ids[near])
        eye = np.array([x, CAMERA_HEIGHT, z])
        out += [_pose(x, z, h, yw) for h, yw in views if _pose_visible(c, eye, yw, h, mine, sub, oid)]
    return out


def _screen(lo: np.ndarray, hi: np.ndarray, ox: np.ndarray, oz: np.ndarray, yw: float, h: float, W: int, H: int,
            tan_h: float, tan_v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Boxes (N, 3) float64 seen from eyes (N,): (N, 4) unclipped pixel rectangles (r0, r1, c0, c1) by the camera's
    formula (clipped at the near plane) up to rounding; a mask of the boxes the camera surely gives an empty
    rectangle (wholly behind the near plane, or wholly beyond one side of the view grown by 4 pixels: the camera's
    rectangle of a box just off screen keeps its 1-pixel margin on screen); a mask of the other boxes whose
    rectangle is unknown (they reach the near plane by under a micrometre)."""
    f, r, u = basis_floats(yw, h)
    p = np.where(_CORNER_BITS[None], hi[:, None, :], lo[:, None, :])  # (N, 8, 3)
    dx, dy, dz = p[..., 0] - ox[:, None], p[..., 1] - CAMERA_HEIGHT, p[..., 2] - oz[:, None]
    cz = dx * f[0] + dy * f[1] + dz * f[2]
    cx, cy = dx * r[0] + dy * r[1] + dz * r[2], dx * u[0] + dy * u[1] + dz * u[2]
    kh, kv = tan_h * (1 + 4 / W) * cz, tan_v * (1 + 4 / H) * cz
    zmin, zmax = cz.min(1), cz.max(1)
    off = (zmax < NEAR - _FLAT) | (cx > kh).all(1) | (cx < -kh).all(1) | (cy > kv).all(1) | (cy < -kv).all(1)
    front = zmin >= NEAR
    with np.errstate(divide="ignore", invalid="ignore"):
        us, vs = cx / cz, cy / cz
    bounds = us.min(1), us.max(1), vs.min(1), vs.max(1)
    if not front.all():  # boxes reaching behind the camera: their part in front of the near plane, as the camera
        bounds = Camera._clipped(np.stack([cx, cy, cz], axis=2), cz, front, *bounds)
    umin, umax, vmin, vmax = bounds
    sx, sy = W / (2 * tan_h), H / (2 * tan_v)
    with np.errstate(invalid="ignore"):
        rect = np.stack([np.floor(-vmax * sy + (H / 2 - 0.5)) - 1, np.floor(-vmin * sy + (H / 2 - 0.5)) + 2,
                         np.floor(umin * sx + (W / 2 - 0.5)) - 1, np.floor(umax * sx + (W / 2 - 0.5)) + 2],
                        axis=1)  # fmt: skip
    return rect, off, ~off & (zmax < NEAR + _FLAT)


def _near_all(parts: Parts, xs: np.ndarray, zs: np.ndarray, fp: tuple[float, ...]) -> np.ndarray:
    """:func:`_near` of every cell at once, (cells, parts): the bounds rounded to float32 first, as numpy rounds a
    Python float compared with a float32 array."""
    bx0, bx1 = np.minimum(xs, fp[0]).astype(np.float32), np.maximum(xs, fp[2]).astype(np.float32)
    bz0, bz1 = np.minimum(zs, fp[1]).astype(np.float32), np.maximum(zs, fp[3]).astype(np.float32)
    lo, hi = parts.lo, parts.hi
    return ((lo[None, :, 0] <= bx1[:, None]) & (hi[None, :, 0] >= bx0[:, None]) & (lo[None, :, 2] <= bz1[:, None])
            & (hi[None, :, 2] >= bz0[:, None]))  # fmt: skip


def visible_poses(c: ControllerState, i: int, horizons: list[float]) -> list[dict]:
    """The same list as :func:`visible_poses_reference`, proving most poses on probe pixels (module docstring)."""
    fp, oid, views, mine, everything = _setup(c, i, horizons)
    cells = _cells(c, fp)
    if not cells:
        return []
    xs, zs = np.array([x for x, _ in cells]), np.array([z for _, z in cells])
    near = _near_all(everything, xs, zs, fp)
    own = everything.ids == oid
    # probes need the object's own boxes among the drawn parts, as they are for every object with boxes
    tv = np.flatnonzero(own) if np.array_equal(np.hstack([everything.lo[own], everything.hi[own]]), mine) else None
    live, probes = _object_screen(c, views, mine.astype(np.float64), xs, zs, tv)
    visible = np.zeros((len(cells), len(views)), bool)
    if probes is not None:
        visible = _proved(c, views, xs, zs, probes, near & ~own, everything)
    out = []
    for n, (x, z) in enumerate(cells):
        todo = [v for v in range(len(views)) if live[n, v] and not visible[n, v]]
        if todo:  # what no probe proves: drawn as the reference draws it
            m = near[n]
            sub = Parts(everything.lo[m], everything.hi[m], everything.ids[m])
            eye = np.array([x, CAMERA_HEIGHT, z])
            visible[n, todo] = [_pose_visible(c, eye, views[v][1], views[v][0], mine, sub, oid) for v in todo]
        out += [_pose(x, z, h, yw) for v, (h, yw) in enumerate(views) if visible[n, v]]
    return out


def _object_screen(c: ControllerState, views: list, mine: np.ndarray, xs: np.ndarray, zs: np.ndarray,
                   tv: np.ndarray | None) -> tuple[np.ndarray, tuple | None]:  # fmt: skip
    """(cells, views) mask of the poses that may have a live object rectangle, and the probes (cell, part index,
    pixel as view * H * W + row * W + col, view) spread over the object boxes' rectangles shrunk by two pixels."""
    cam = c.camera
    W, H, n_tv, n_cells = cam.width, cam.height, len(mine), len(xs)
    cell, box = np.repeat(np.arange(n_cells), n_tv), np.tile(np.arange(n_tv), n_cells)
    live = np.zeros((n_cells, len(views)), bool)
    probes: list[tuple[np.ndarray, ...]] = []
    steps = np.arange(PROBES)
    for v, (h, yw) in enumerate(views):
        rect, off, unknown = _screen(mine[box, :3], mine[box, 3:], xs[cell], zs[cell], yw, h, W, H, cam.tan_h,
                                     cam.tan_v)  # fmt: skip
        grown = np.clip(rect + [-1, 1, -1, 1], 0, [H, H, W, W])
        on = ~off & (unknown | ((grown[:, 0] < grown[:, 1]) & (grown[:, 2] < grown[:, 3])))
        live[:, v] = on.reshape(n_cells, n_tv).any(1)
        if tv is None:
            continue
        inner = np.clip(rect + [2, -2, 2, -2], 0, [H, H, W, W]).astype(np.int64)
        k = np.flatnonzero(~off & ~unknown & (inner[:, 0] < inner[:, 1]) & (inner[:, 2] < inner[:, 3]))
        inner = inner[k]
        rows = inner[:, :1] + (inner[:, 1:2] - 1 - inner[:, :1]) * steps // (PROBES - 1)  # (k, PROBES)
        cols = inner[:, 2:3] + (inner[:, 3:4] - 1 - inner[:, 2:3]) * steps // (PROBES - 1)
        pix = (rows[:, :, None] * W + cols[:, None, :]).reshape(len(k), PROBES * PROBES)
        n = pix.shape[1]
        probes.append((np.repeat(cell[k], n), np.repeat(tv[box[k]], n), (v * H * W + pix).ravel(),
                       np.full(len(k) * n, v)))  # fmt: skip
    if tv is None:
        return live, None
    return live, tuple(np.concatenate([p[j] for p in probes]) for j in range(4))


def _proved(c: ControllerState, views: list, xs: np.ndarray, zs: np.ndarray, probes: tuple, others: np.ndarray,
            parts: Parts) -> np.ndarray:  # fmt: skip
    """(cells, views): the poses some probe proves visible (step 3 of the module docstring); ``others``
    (cells, parts) the near boxes that are not the object's."""
    cam, V, n_cells = c.camera, len(views), len(xs)
    W, H = cam.width, cam.height
    cell, part, pix, view = probes
    rays = [cam.rays(yw, h) for h, yw in views]
    ix, iy, iz, dy = (np.stack([np.broadcast_to(getattr(r, a), (H, W)).ravel() for r in rays]).ravel().take(pix)
                      for a in ("ix", "iy", "iz", "dy"))  # fmt: skip
    ox, oz = xs.take(cell), zs.take(cell)
    lo64, hi64 = parts.lo.astype(np.float64), parts.hi.astype(np.float64)
    shell = c.renderer.shell_depth_at(ix, iy, iz, dy, ox, CAMERA_HEIGHT, oz)
    tn, tf = slab_at(lo64.take(part, 0), hi64.take(part, 0), ox, CAMERA_HEIGHT, oz, ix, iy, iz)
    seen = (tn <= tf) & (tn > NEAR) & (tn < shell)
    pose = cell * V + view
    q = np.flatnonzero(seen)
    if len(q):
        # the bounding box of each pose's probes that see the object
        rc = pix.take(q) % (H * W)
        r, col, pq = rc // W, rc % W, pose.take(q)
        box = np.empty((4, n_cells * V), np.int64)
        box[0], box[1], box[2], box[3] = H * W, -1, H * W, -1
        np.minimum.at(box[0], pq, r)
        np.maximum.at(box[1], pq, r)
        np.minimum.at(box[2], pq, col)
        np.maximum.at(box[3], pq, col)
        cp, cq = _occluders(c, views, xs, zs, others, box, lo64, hi64)
        start = np.searchsorted(cp, pq, "left")
        count = np.searchsorted(cp, pq, "right") - start
        pair = np.repeat(q, count)  # one pair per (probe that sees the object, candidate occluder of its pose)
        pj = cq[np.repeat(start - np.cumsum(count) + count, count) + np.arange(count.sum())]
        jn, jf = slab_at(lo64.take(pj, 0), hi64.take(pj, 0), ox.take(pair), CAMERA_HEIGHT, oz.take(pair),
                         ix.take(pair), iy.take(pair), iz.take(pair))  # fmt: skip
        hidden = (jn <= jf) & (jn > NEAR) & (jn <= tn.take(pair))  # a tie counts as hidden
        seen[pair[hidden]] = False
    out = np.zeros(n_cells * V, bool)
    out[pose[seen]] = True
    return out.reshape(n_cells, V)


def _occluders(c: ControllerState, views: list, xs: np.ndarray, zs: np.ndarray, others: np.ndarray,
               box: np.ndarray, lo64: np.ndarray, hi64: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Candidate occluders (pose = cell * views + view, part index), sorted by pose: per pose, the boxes of
    ``others`` (cells, parts) not surely off screen whose rectangle, grown by 2 pixels, meets the pixels
    ``box`` (4, poses) = rows min/max, columns min/max (max -1: none), or whose rectangle is unknown. Every box
    the reference draws on one of those pixels is among them."""
    cam, V, n_cells = c.camera, len(views), len(xs)
    cand_pose, cand_part = [], []
    for v, (h, yw) in enumerate(views):
        oc, op = np.nonzero(others & (box[1].reshape(n_cells, V)[:, v] >= 0)[:, None])
        rect, off, unknown = _screen(lo64[op], hi64[op], xs[oc], zs[oc], yw, h, cam.width, cam.height, cam.tan_h,
                                     cam.tan_v)  # fmt: skip
        pb = box[:, oc * V + v]
        meet = (rect[:, 0] - 2 <= pb[1]) & (rect[:, 1] + 2 > pb[0]) & (rect[:, 2] - 2 <= pb[3]) & \
            (rect[:, 3] + 2 > pb[2])  # fmt: skip
        keep = np.flatnonzero(~off & (unknown | meet))
        cand_pose.append(oc[keep] * V + v)
        cand_part.append(op[keep])
    cp, cq = np.concatenate(cand_pose), np.concatenate(cand_part)
    order = np.argsort(cp, kind="stable")
    return cp[order], cq[order]
