"""GetPositionsObjectVisibleFrom: the probing algorithm gives exactly the reference's list (every pose's region drawn)."""

from __future__ import annotations

import random

import numpy as np
import pytest

from colman.scenes import SCENE_SETS
from colman.sim.embedded import EmbeddedController
from colman.sim.embedded.controller import visibility as vis
from colman.sim.embedded.rendering.buffers import Parts
from colman.sim.embedded.rendering.render import slab_at

# 2-3 rooms of each split, L-shaped ones among them (FloorPlan202, 211, 224, 226 have two floor rectangles)
ROOMS = ("FloorPlan202", "FloorPlan205", "FloorPlan211", "FloorPlan224", "FloorPlan223", "FloorPlan226", "FloorPlan229")


def _placements(c: EmbeddedController, room: str, n: int, rng: random.Random, stats: dict | None = None):
    """n dynamic TV placements (as the task's sampler makes them: a reachable spot, one of 4 rotations)."""
    done = 0
    while done < n:
        c.reset(room, seed=rng.randrange(1000))
        c.step(action="DisableAllObjectsOfType", objectType="Television")
        spots = c.step(action="GetReachablePositions").metadata["actionReturn"]
        spot = spots[rng.randrange(len(spots))]
        rot = {"x": 0.0, "y": 90.0 * (done % 4), "z": 0.0}  # every rotation in turn
        ev = c.step(action="CreateObjectOnFloor", objectType="Television", position=spot, rotation=rot)
        if ev.metadata["lastActionSuccess"]:
            done += 1
            yield c.table.index(ev.metadata["actionReturn"])


def _same(c: EmbeddedController, i: int, horizons: list[float]) -> int:
    fast = vis.visible_poses(c, i, horizons)
    ref = vis.visible_poses_reference(c, i, horizons)
    assert fast == ref  # the same dicts in the same order
    return len(ref)


def test_the_split_rooms_are_covered():
    for split in ("living-train", "living-val", "living-test"):
        assert set(ROOMS) & set(SCENE_SETS[split]), split


@pytest.mark.parametrize("room", ROOMS)
def test_dynamic_placements_give_the_reference_list(room):
    c = EmbeddedController(scene=room, seed=0, width=84, height=84)
    rng = random.Random(room)
    seen = sum(_same(c, i, [0.0]) for i in _placements(c, room, 8, rng))
    assert seen > 0  # the TV was visible from somewhere


def test_other_horizons_distances_rotation_steps_and_sizes_give_the_reference_list():
    rng = random.Random(5)
    # an odd size has a centre column whose ray runs exactly along an axis; 30-degree turns are not axis-aligned
    for room, kw, horizons in (
        ("FloorPlan206", {"width": 84, "height": 84, "visibilityDistance": 2.5}, [0.0]),
        ("FloorPlan221", {"width": 84, "height": 84}, [30.0, -30.0, 60.0]),
        ("FloorPlan228", {"width": 41, "height": 41, "rotateStepDegrees": 30.0}, [0.0, 30.0]),
        ("FloorPlan218", {"width": 64, "height": 48, "visibilityDistance": 1.75}, [0.0]),
        ("FloorPlan219", {"width": 84, "height": 84, "visibilityDistance": 9.0}, [0.0]),  # walls hide it, L-shaped
    ):
        c = EmbeddedController(scene=room, seed=0, **kw)
        seen = sum(_same(c, i, horizons) for i in _placements(c, room, 4, rng))
        assert seen > 0, room


def test_every_object_of_a_static_room_gives_the_reference_list():
    """The scene's own TV, the floor, windows and paintings on the walls, small things on furniture."""
    c = EmbeddedController(scene="FloorPlan216", seed=0, width=84, height=84)
    seen = [_same(c, i, [0.0]) for i in range(len(c.table.objects))]
    assert sum(n > 0 for n in seen) > 30


def test_the_action_answers_with_the_probing_algorithm():
    c = EmbeddedController(scene="FloorPlan201", seed=0, width=84, height=84)
    tv = c.scene.television.object_id
    got = c.step(action="GetPositionsObjectVisibleFrom", objectId=tv, horizons=[0, 30]).metadata["actionReturn"]
    assert got == vis.visible_poses_reference(c, c.table.index(tv), [0.0, 30.0]) and got


def test_the_near_boxes_of_all_cells_at_once_equal_each_cells():
    for room in ROOMS[:3]:
        c = EmbeddedController(scene=room, seed=0)
        obj = c.table.objects[c.table.index(c.scene.television.object_id)]
        fp, _, _, _, everything = vis._setup(c, c.table.index(obj.object_id), [0.0])
        cells = vis._cells(c, fp)
        xs, zs = np.array([x for x, _ in cells]), np.array([z for _, z in cells])
        each = np.stack([vis._near(everything, x, z, fp) for x, z in cells])
        assert np.array_equal(vis._near_all(everything, xs, zs, fp), each)


def test_most_visible_poses_are_proved_without_drawing(monkeypatch):
    """The point of the probes: only a few poses fall back to drawing their region."""
    drawn = []
    real = vis._pose_visible
    monkeypatch.setattr(vis, "_pose_visible", lambda *a: drawn.append(real(*a)) or drawn[-1])
    c = EmbeddedController(scene="FloorPlan209", seed=0, width=84, height=84)
    rng = random.Random(1)
    found = sum(len(vis.visible_poses(c, i, [0.0])) for i in _placements(c, "FloorPlan209", 6, rng))
    assert found > 40
    assert len(drawn) < 0.25 * found  # the poses drawn are mostly the ones the TV is hidden from


# ---- the facts the proof rests on (module docstring of colman.sim.embedded.controller.visibility) -------------
VIEWS = ((0.0, 0.0), (0.0, 90.0), (0.0, 30.0), (30.0, 180.0), (-30.0, 270.0), (60.0, 45.0))  # (horizon, yaw)


def _clip(rect: np.ndarray, H: int, W: int) -> np.ndarray:
    return np.clip(rect, 0, [H, H, W, W]).astype(np.int64)


def _inside(inner: np.ndarray, outer: np.ndarray) -> bool:
    """Rectangle inner (r0, r1, c0, c1) is empty or within outer."""
    if inner[0] >= inner[1] or inner[2] >= inner[3]:
        return True
    return bool(outer[0] <= inner[0] and inner[1] <= outer[1] and outer[2] <= inner[2] and inner[3] <= outer[3])


def test_screen_rectangles_are_the_cameras_within_a_pixel_and_off_means_empty():
    c = EmbeddedController(scene="FloorPlan201", seed=0, width=84, height=84)
    cam, rng = c.camera, np.random.default_rng(4)
    n = 3000
    centre = rng.uniform(-3, 3, (n, 3)) + [0, 1.5, 0]
    centre[: n // 4, [0, 2]] = rng.uniform(-0.4, 0.4, (n // 4, 2))  # boxes around the camera: cut by the near plane
    size = rng.uniform(0.02, 1.5, (n, 3))
    lo, hi = (centre - size / 2).astype(np.float32), (centre + size / 2).astype(np.float32)
    eye = np.array([0.0, 1.5, 0.0])
    off_seen = 0
    for h, yw in VIEWS:
        rect, off, unknown = vis._screen(lo.astype(np.float64), hi.astype(np.float64), np.zeros(n), np.zeros(n), yw, h,
                                         84, 84, cam.tan_h, cam.tan_v)  # fmt: skip
        many = cam.project_boxes(lo, hi, eye, yw, h)  # more than 8 boxes: the camera's vectorised path
        for k in range(n):
            few = cam.project_boxes(lo[k : k + 1], hi[k : k + 1], eye, yw, h)[0]  # one box: the Python path
            for got in (few, many[k]):
                if off[k]:
                    assert got[0] >= got[1] or got[2] >= got[3], (k, yw, h)
                elif not unknown[k]:
                    assert _inside(got, _clip(rect[k] + [-1, 1, -1, 1], 84, 84)), (k, yw, h)
                    assert _inside(_clip(rect[k] + [1, -1, 1, -1], 84, 84), got), (k, yw, h)
        off_seen += int(off.sum())
    assert off_seen > 1000


def _poses_of(c: EmbeddedController, i: int, horizons: list[float]):
    fp, oid, views, mine, everything = vis._setup(c, i, horizons)
    cells = vis._cells(c, fp)
    xs, zs = np.array([x for x, _ in cells]), np.array([z for _, z in cells])
    return fp, oid, views, mine, everything, cells, xs, zs


def test_live_poses_and_probes_lie_where_the_reference_draws():
    """Every pose with a live object rectangle is kept; every probe lies in its box's rectangle as region_ids draws it."""
    rng, probes_checked = random.Random(8), 0
    for room, horizons in (("FloorPlan211", [0.0]), ("FloorPlan223", [30.0, 0.0])):
        c = EmbeddedController(scene=room, seed=0, width=84, height=84)
        cam = c.camera
        for i in _placements(c, room, 3, rng):
            fp, oid, views, mine, everything, cells, xs, zs = _poses_of(c, i, horizons)
            live, (p_cell, p_part, p_pix, p_view) = vis._object_screen(c, views, mine.astype(np.float64), xs, zs,
                                                                       np.flatnonzero(everything.ids == oid))  # fmt: skip
            for n, (x, z) in enumerate(cells):
                eye = np.array([x, 1.5, z])
                near = vis._near(everything, x, z, fp)
                index = np.cumsum(near) - 1  # part index -> index within the drawn (near) parts
                for v, (h, yw) in enumerate(views):
                    ref = cam.project_boxes(mine[:, :3], mine[:, 3:], eye, yw, h)
                    assert live[n, v] or not (ref[:, 1] > ref[:, 0]).any()
                    drawn = cam.project_boxes(everything.lo[near], everything.hi[near], eye, yw, h)
                    for k in np.flatnonzero((p_cell == n) & (p_view == v)):
                        r, col = divmod(int(p_pix[k]) % (84 * 84), 84)
                        r0, r1, c0, c1 = drawn[index[p_part[k]]]
                        assert r0 <= r < r1 and c0 <= col < c1
                        probes_checked += 1
    assert probes_checked > 1000


def test_every_box_the_reference_draws_on_the_probed_pixels_is_a_candidate_occluder():
    rng, checked = np.random.default_rng(9), 0
    for room in ("FloorPlan202", "FloorPlan227"):
        c = EmbeddedController(scene=room, seed=0, width=84, height=84)
        cam = c.camera
        for i in _placements(c, room, 6, random.Random(room)):
            fp, oid, views, mine, everything, cells, xs, zs = _poses_of(c, i, [0.0, 30.0])
            others = vis._near_all(everything, xs, zs, fp) & (everything.ids != oid)
            V = len(views)
            a, b = np.sort(rng.integers(0, 84, (2, 2, len(cells) * V)), axis=0)  # a random pixel box per pose
            box = np.stack([a[0], b[0], a[1], b[1]])
            lo64, hi64 = everything.lo.astype(np.float64), everything.hi.astype(np.float64)
            cp, cq = vis._occluders(c, views, xs, zs, others, box, lo64, hi64)
            cands = set(zip(cp.tolist(), cq.tolist(), strict=True))
            for n, (x, z) in enumerate(cells):
                near = vis._near(everything, x, z, fp)
                parts = np.flatnonzero(near)
                for v, (h, yw) in enumerate(views):
                    rects = cam.project_boxes(everything.lo[near], everything.hi[near], np.array([x, 1.5, z]), yw, h)
                    r0, r1, c0, c1 = box[:, n * V + v]
                    for j, (q0, q1, s0, s1) in zip(parts, rects, strict=True):
                        if others[n, j] and q0 <= r1 and q1 > r0 and s0 <= c1 and s1 > c0:  # it meets the box
                            assert (n * V + v, j) in cands
                            checked += 1
    assert checked > 150


@pytest.mark.parametrize("room", ["FloorPlan202", "FloorPlan219"])  # L-shaped: the walk into the other rectangle
def test_the_shell_depth_at_single_pixels_equals_the_shell(room):
    c = EmbeddedController(scene=room, seed=0, width=84, height=84)
    cam, rng = c.camera, np.random.default_rng(3)
    cells = c.reachable_cells()
    for h, yw in VIEWS:
        rays = cam.rays(yw, h)
        for ci, cj in [cells[k] for k in rng.choice(len(cells), 12, replace=False)]:
            o = np.array([ci * c.grid, 1.5, cj * c.grid])
            t, _, _ = c.renderer.shell(rays, o)
            full = [np.broadcast_to(getattr(rays, a), (84, 84)).ravel() for a in ("ix", "iy", "iz", "dy")]
            n = 84 * 84
            got = c.renderer.shell_depth_at(*full, np.full(n, o[0]), 1.5, np.full(n, o[2]))
            assert np.array_equal(got, t.ravel())


def test_the_slab_test_at_single_pixels_equals_the_drawn_depths():
    c = EmbeddedController(scene="FloorPlan204", seed=0, width=84, height=84)
    cam, parts = c.camera, c.table.static_parts
    x, z = (v * c.grid for v in c.reachable_cells()[5])
    o = np.array([x, 1.5, z])
    hits = 0
    for h, yw in VIEWS:
        rays = cam.rays(yw, h)
        full = [np.broadcast_to(getattr(rays, a), (84, 84)).ravel() for a in ("ix", "iy", "iz")]
        for k in range(len(parts)):
            t = np.full((84, 84), np.inf, np.float32)
            code, face = np.full((84, 84), -1, np.int32), np.zeros((84, 84), np.int8)
            one = Parts(parts.lo[k : k + 1], parts.hi[k : k + 1], parts.ids[k : k + 1])
            c.renderer.draw(rays, o, one, np.array([[0, 84, 0, 84]]), t, code, face)
            n = 84 * 84
            lo, hi = np.repeat(one.lo.astype(np.float64), n, 0), np.repeat(one.hi.astype(np.float64), n, 0)
            tn, tf = slab_at(lo, hi, np.full(n, x), 1.5, np.full(n, z), *full)
            hit = (tn <= tf) & (tn > 0.01)
            assert np.array_equal(hit, code.ravel() == 0)
            assert np.array_equal(tn[hit], t.ravel()[hit])
            hits += int(hit.sum())
    assert hits > 1000
