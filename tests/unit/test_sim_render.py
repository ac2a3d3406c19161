"""The renderer: hand-checked depths and projections; the cached and composited paths equal the naive renderer."""

from __future__ import annotations

import numpy as np
import pytest

from colman.sim.embedded import EmbeddedController
from colman.sim.embedded.controller.table import BODY_BASE
from colman.sim.embedded.controller.world import CAMERA_HEIGHT, agent_parts
from colman.sim.embedded.rendering.buffers import Parts
from colman.sim.embedded.rendering.camera import Camera
from colman.sim.embedded.rendering.render import ID_WALL, render_naive
from colman.sim.embedded.rendering.shading import Work, shade


def _controller(scene: str = "FloorPlan201", **kw) -> EmbeddedController:
    return EmbeddedController(scene=scene, seed=0, **kw)


def test_a_box_straight_ahead_projects_to_the_centre():
    cam = Camera(84, 84, 90.0)
    lo, hi = np.array([[-0.1, 1.4, 1.9]]), np.array([[0.1, 1.6, 2.1]])
    r0, r1, c0, c1 = cam.project_boxes(lo, hi, np.array([0.0, 1.5, 0.0]), 0.0, 0.0)[0]
    # the near face spans x/z = +-0.1/1.9 -> +-0.0526 of the half width (42 px) -> about 2.2 px each side
    assert r0 <= 39 and r1 >= 45 and c0 <= 39 and c1 >= 45 and r1 - r0 <= 10 and c1 - c0 <= 10
    behind = cam.project_boxes(lo - [0, 0, 4], hi - [0, 0, 4], np.array([0.0, 1.5, 0.0]), 0.0, 0.0)[0]
    assert (behind[1] <= behind[0]) or (behind[3] <= behind[2])


def test_depth_to_a_wall_and_to_the_floor_by_hand():
    c = _controller(width=85, height=85)  # odd size: the centre pixel looks exactly forward
    scene = c.scene
    x0, z0, x1, z1 = scene.bounds
    assert len(scene.floor_rects) == 1
    found = False
    for i, j in c.reachable_cells():
        ev = c.step(action="TeleportFull", position={"x": i * 0.25, "y": 0.9, "z": j * 0.25}, rotation=0, horizon=0)
        e = ev.events[0]
        if not ev.metadata["lastActionSuccess"] or e.instance_segmentation_frame[42, 42] != ID_WALL:
            continue
        assert e.depth_frame[42, 42] == pytest.approx(z1 - j * 0.25, abs=1e-4)  # facing +z: the far wall
        floor_id = next(k for k, o in zip(c.table.ids, c.table.objects, strict=True) if o.object_type == "Floor")
        if e.instance_segmentation_frame[84, 42] == floor_id:
            tan = (1 - 1 / 85) * 1.0  # ndc of the bottom row centre for a 90 degree field of view
            assert e.depth_frame[84, 42] == pytest.approx(CAMERA_HEIGHT / tan, rel=1e-5)
            found = True
            break
    assert found


@pytest.mark.parametrize(
    ("scene", "kw", "horizon"),
    [("FloorPlan201", {}, 0.0), ("FloorPlan202", {}, 0.0), ("FloorPlan206", {"width": 64, "height": 48}, 30.0),
     ("FloorPlan211", {"width": 40, "height": 40, "fieldOfView": 60.0}, -20.0)],
)  # fmt: skip
def test_fast_render_equals_the_naive_renderer(scene, kw, horizon):
    c = _controller(scene, **kw)
    cells = c.reachable_cells()
    rng = np.random.default_rng(1)
    for k in rng.choice(len(cells), 6, replace=False):
        i, j = cells[k]
        o = np.array([i * c.grid, CAMERA_HEIGHT, j * c.grid])
        yaw = float(rng.choice([0.0, 30.0, 90.0, 180.0, 270.0]))
        fast = c.renderer.render(o, yaw, horizon, c.table.static_parts)
        slow = render_naive(c.renderer, o, yaw, horizon, c.table.static_parts)
        assert np.array_equal(fast.ids, slow.ids)
        assert np.array_equal(fast.depth, slow.depth)
        assert np.array_equal(fast.rgb, slow.rgb)


def test_cached_and_composited_views_equal_a_full_naive_render():
    """Static cache + TV layer + pasted agent sprite = drawing everything at once."""
    c = _controller("FloorPlan203")
    tv = c.scene.television
    ev = c.step(action="GetPositionsObjectVisibleFrom", objectId=tv.object_id)
    checked = 0
    for pose in ev.metadata["actionReturn"][:40]:
        ev0 = c.step(action="TeleportFull", position=pose, rotation=pose["rotation"], horizon=0, agentId=0)
        if not ev0.metadata["lastActionSuccess"]:
            continue
        # put agent 1 one or two cells in front of agent 0, where it is likely in view
        a = np.radians(pose["rotation"])
        for dist in (0.5, 0.75, 1.0):
            p1 = {"x": round(pose["x"] + np.sin(a) * dist, 2), "y": 0.9, "z": round(pose["z"] + np.cos(a) * dist, 2)}
            if c.step(action="TeleportFull", position=p1, rotation=90, horizon=0, agentId=1).metadata[
                "lastActionSuccess"
            ]:
                break
        e = c.last_event.events[0]
        frame, ids, depth = e.frame, e.instance_segmentation_frame, e.depth_frame
        snap_pose = e._snap.poses[0]
        everything = Parts.concat([c.table.static_parts, c.table.moving_parts, agent_parts(1, e._snap.poses[1])])
        ref = render_naive(c.renderer, snap_pose.eye(), snap_pose.rotation, snap_pose.horizon, everything)
        same = ids == ref.ids
        assert same.mean() > 0.999
        assert np.allclose(depth[same], ref.depth[same], atol=1e-4)
        assert np.abs(frame.astype(int) - ref.rgb.astype(int))[same].max() <= 2
        checked += (ids == BODY_BASE + 1).any()
    assert checked >= 3  # the other agent's body was in view and drawn in several of them


def test_region_render_matches_the_full_render():
    c = _controller("FloorPlan209")
    i, j = c.reachable_cells()[len(c.reachable_cells()) // 2]
    o = np.array([i * 0.25, CAMERA_HEIGHT, j * 0.25])
    full = c.renderer.render(o, 90.0, 0.0, c.table.static_parts)
    region = (10, 50, 20, 70)
    ids = c.renderer.region_ids(o, 90.0, 0.0, c.table.static_parts, region)
    assert np.array_equal(ids, full.ids[10:50, 20:70])


@pytest.mark.parametrize("plain", [False, True])
def test_pixel_shading_equals_frame_shading_on_any_shape(plain):
    """shade() without scratch arrays (sprites: flat pixels, one (3, n) colour product) = the frame path's loop."""
    c = _controller("FloorPlan201")
    pal = c.renderer.palette
    rng = np.random.default_rng(2)
    shape = (9, 13)
    ids = rng.integers(0, len(pal.base), shape).astype(np.intp)
    if plain:
        ids[:] = BODY_BASE  # an agent's body: PLAIN
    normal = rng.integers(0, 6, shape).astype(np.int8)
    px, py, pz = (rng.uniform(-3, 6, shape).astype(np.float32) for _ in range(3))
    depth = rng.uniform(0.2, 8, shape).astype(np.float32)
    pattern = pal.pattern[ids]
    frame = shade(pal.columns, ids, pattern, normal, px, py, pz, depth, plain=plain, work=Work(shape))
    assert np.array_equal(shade(pal.columns, ids, pattern, normal, px, py, pz, depth, plain=plain), frame)
    flat = shade(pal.columns, ids.ravel(), pattern.ravel(), normal.ravel(), px.ravel(), py.ravel(), pz.ravel(),
                 depth.ravel(), plain=plain)  # fmt: skip
    assert flat.flags.c_contiguous and np.array_equal(flat, frame.reshape(-1, 3))
    assert len(np.unique(flat.reshape(-1, 3), axis=0)) > 20  # real colours, not one clipped value
