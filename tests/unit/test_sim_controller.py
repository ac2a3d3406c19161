"""The embedded controller: grid moves, failures, determinism, visibility vs masks, object actions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colman.errors import ColmanError
from colman.sim.embedded import EmbeddedController
from colman.sim.embedded.controller.table import BODY_BASE, HEAD_BASE, VISOR_BASE
from colman.sim.embedded.geometry import AGENT_RADIUS, point_rect_distance, point_segment_distance
from colman.sim.embedded.rooms.catalogue import SCENE_NAMES, load_scene


def _pose(ev, agent=0):
    a = ev.events[agent].metadata["agent"]
    return a["position"]["x"], a["position"]["z"], a["rotation"]["y"], a["cameraHorizon"]


def _open_cell(c):
    """A reachable cell with all four neighbours reachable, as a position dict."""
    cells = set(c.reachable_cells())
    for i, j in c.reachable_cells():
        if all(n in cells for n in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1))):
            return {"x": i * c.grid, "y": 0.9, "z": j * c.grid}
    raise AssertionError("no open cell")


@pytest.fixture()
def c():
    ctrl = EmbeddedController(scene="FloorPlan204", seed=3)
    yield ctrl
    ctrl.stop()


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_reachable_positions_never_inside_furniture_or_walls(name):
    c = EmbeddedController(scene=name, width=16, height=16)
    pos = c.step(action="GetReachablePositions").metadata["actionReturn"]
    scene = load_scene(name)
    xs, zs = np.array([p["x"] for p in pos]), np.array([p["z"] for p in pos])
    obstacles = np.array([o.footprint for o in scene.objects if o.obstacle])
    assert point_rect_distance(xs, zs, obstacles).min() >= AGENT_RADIUS - 1e-9
    assert point_segment_distance(xs, zs, scene.walls).min() >= AGENT_RADIUS - 1e-9
    inside = [any(r[0] < x < r[2] and r[1] < z < r[3] for r in scene.floor_rects) for x, z in zip(xs, zs, strict=True)]
    assert all(inside) and len(pos) >= 150
    assert all(abs(v / 0.25 - round(v / 0.25)) < 1e-9 for v in np.r_[xs, zs])


def test_moves_and_rotations_change_the_pose_exactly(c):
    start = _open_cell(c)
    c.step(action="TeleportFull", position=start, rotation=0, horizon=0, agentId=0)
    c.step(action="TeleportFull", position={"x": -50, "y": 0.9, "z": -50}, forceAction=True, agentId=1)  # far away
    x, z = start["x"], start["z"]
    for action, (dx, dz) in [("MoveAhead", (0, 0.25)), ("MoveBack", (0, -0.25)), ("MoveRight", (0.25, 0)),
                             ("MoveLeft", (-0.25, 0))]:  # fmt: skip
        ev = c.step(action=action)
        assert ev.metadata["lastActionSuccess"], ev.metadata["errorMessage"]
        assert _pose(ev)[:2] == pytest.approx((x + dx, z + dz), abs=1e-9)
        c.step(action="TeleportFull", position=start, rotation=0, horizon=0)
    assert _pose(c.step(action="RotateRight"))[2] == 90.0
    assert _pose(c.step(action="RotateLeft"))[2] == 0.0
    assert _pose(c.step(action="RotateLeft"))[2] == 270.0
    assert _pose(c.step(action="RotateRight", degrees=30))[2] == 300.0
    assert _pose(c.step(action="LookDown"))[3] == 30.0
    ev = c.step(action="LookDown", degrees=40)  # 70 is past AI2-THOR's 60 degree limit
    assert not ev.metadata["lastActionSuccess"] and _pose(ev)[3] == 30.0


def test_moving_into_a_wall_fails_and_leaves_the_pose(c):
    c.step(action="TeleportFull", position=_open_cell(c), rotation=90, horizon=0)
    for _ in range(60):
        before = _pose(c.last_event)
        ev = c.step(action="MoveAhead")
        if not ev.metadata["lastActionSuccess"]:
            assert _pose(ev) == before and "blocked" in ev.metadata["errorMessage"]
            break
    else:
        raise AssertionError("never hit anything")


def test_agents_block_each_other_and_see_each_other(c):
    start = _open_cell(c)
    c.step(action="TeleportFull", position=start, rotation=0, horizon=0, agentId=0)
    ahead = {"x": start["x"], "y": 0.9, "z": start["z"] + 0.25}
    assert c.step(action="TeleportFull", position=ahead, rotation=180, agentId=1).metadata["lastActionSuccess"]
    ev = c.step(action="MoveAhead", agentId=0)
    assert not ev.metadata["lastActionSuccess"] and "agent 1" in ev.metadata["errorMessage"]
    assert _pose(ev)[:2] == pytest.approx((start["x"], start["z"]))
    assert not c.step(action="TeleportFull", position=start, agentId=1).metadata["lastActionSuccess"]
    ids = ev.events[0].instance_segmentation_frame
    assert np.isin(ids, [BODY_BASE + 1, HEAD_BASE + 1, VISOR_BASE + 1]).mean() > 0.2  # agent 1 fills the view
    hidden = EmbeddedController(scene="FloorPlan204", seed=3, makeAgentsVisible=False)
    hidden.step(action="TeleportFull", position=start, rotation=0, horizon=0, agentId=0)
    hidden.step(action="TeleportFull", position=ahead, rotation=180, agentId=1)
    assert not np.isin(hidden.last_event.events[0].instance_segmentation_frame, [BODY_BASE + 1, HEAD_BASE + 1]).any()


def test_thirty_degree_turns_and_moves(c):
    c.reset("FloorPlan204", rotateStepDegrees=30.0)
    c.step(action="TeleportFull", position=_open_cell(c), rotation=0, horizon=0)
    c.step(action="TeleportFull", position={"x": -50, "y": 0.9, "z": -50}, forceAction=True, agentId=1)
    x, z, _, _ = _pose(c.last_event)
    c.step(action="RotateRight")
    ev = c.step(action="MoveAhead")
    assert ev.metadata["lastActionSuccess"]
    assert _pose(ev)[:3] == pytest.approx((x + 0.125, z + 0.25 * math.sqrt(3) / 2, 30.0), abs=1e-6)
    for _ in range(11):
        ev = c.step(action="RotateRight")
    assert _pose(ev)[2] == 0.0


def test_failures_never_raise(c):
    for kwargs in ({"action": "Fly"}, {"action": "MoveAhead", "speed": 3}, {"action": "RotateLeft", "degrees": "a"},
                   {"action": "TeleportFull", "position": {"x": 0.0}}, {"action": "MoveAhead", "agentId": 7},
                   {"action": "TeleportFull", "position": {"x": -9, "y": 0.9, "z": -9}},
                   {"action": "DisableAllObjectsOfType", "objectType": "Dragon"},
                   {"action": "TeleportObject", "objectId": "nope", "position": {"x": 1, "y": 1, "z": 1}},
                   {"action": "GetPositionsObjectVisibleFrom", "objectId": "nope"}):  # fmt: skip
        ev = c.step(**kwargs)
        assert ev.metadata["lastActionSuccess"] is False and ev.metadata["errorMessage"], kwargs
    assert c.step(action="Pass").metadata["lastActionSuccess"]
    assert c.step({"action": "RotateLeft", "agentId": 1}).metadata["agentId"] == 1


def test_constructor_misuse_raises_a_colman_error():
    for kw in ({"agentCount": 9}, {"gridSize": 0}, {"bogus": 1}, {"width": "big"}, {"makeAgentsVisible": "yes"}):
        with pytest.raises(ColmanError):
            EmbeddedController(**kw)
    with pytest.raises(ColmanError):
        EmbeddedController().step(action="Pass")


def test_same_scene_same_seed_same_frames():
    a = EmbeddedController(scene="FloorPlan215", seed=7)
    b = EmbeddedController(scene="FloorPlan215", seed=7)
    for action in ("RotateRight", "MoveAhead", "MoveAhead", "RotateLeft", "MoveAhead"):
        ea, eb = a.step(action=action, agentId=1), b.step(action=action, agentId=1)
        for k in range(2):
            assert np.array_equal(ea.events[k].frame, eb.events[k].frame)
            assert ea.events[k].metadata["objects"] == eb.events[k].metadata["objects"]
    assert _pose(EmbeddedController(scene="FloorPlan215", seed=8).last_event) != _pose(a.reset("FloorPlan215", seed=7))


def test_visibility_agrees_with_masks_boxes_and_the_distance_rule():
    c = EmbeddedController(scene="FloorPlan212", seed=1, width=64, height=64)
    rng = np.random.default_rng(0)
    cells = c.reachable_cells()
    seen_any = 0
    for k in rng.choice(len(cells), 25, replace=False):
        i, j = cells[k]
        ev = c.step(action="TeleportFull", position={"x": i * 0.25, "y": 0.9, "z": j * 0.25},
                    rotation=float(rng.choice([0, 90, 180, 270])), horizon=0)  # fmt: skip
        e = ev.events[0]
        masks, boxes, counts = e.instance_masks, e.instance_detections2D, e.instance_counts
        for o in e.metadata["objects"]:
            oid = o["objectId"]
            assert o["visible"] == (oid in masks and o["distance"] <= 1.25)
            if oid in masks:
                m = masks[oid]
                rows, cols = np.nonzero(m)
                assert counts[oid] == m.sum() > 0
                assert boxes[oid] == (cols.min(), rows.min(), cols.max(), rows.max())
        seen_any += sum(o["visible"] for o in e.metadata["objects"])
        assert set(boxes) == set(masks) == set(counts)
    assert seen_any > 10


def test_an_event_shows_the_world_as_it_was_at_its_step(c):
    ev = c.step(action="Pass")
    c.step(action="RotateRight")
    c.step(action="DisableAllObjectsOfType", objectType="Television")
    fresh = EmbeddedController(scene="FloorPlan204", seed=3).step(action="Pass")
    assert np.array_equal(ev.events[0].frame, fresh.events[0].frame)
    assert ev.metadata["objects"] == fresh.metadata["objects"]


def test_tv_removal_creation_visible_from_and_lift(c):
    tv = c.scene.television.object_id
    c.step(action="DisableAllObjectsOfType", objectType="Television")
    assert not c.last_event.events[0].objects_by_type("Television")
    ev = c.step(action="CreateObjectOnFloor", objectType="Television", seed=5)
    assert ev.metadata["lastActionSuccess"], ev.metadata["errorMessage"]
    new = ev.metadata["actionReturn"]
    assert new != tv and ev.events[0].get_object(new)["position"]["y"] < 0.6  # on the floor
    again = EmbeddedController(scene="FloorPlan204", seed=3)
    again.step(action="DisableAllObjectsOfType", objectType="Television")
    assert again.step(action="CreateObjectOnFloor", objectType="Television", seed=5).metadata["actionReturn"] == new
    poses = c.step(action="GetPositionsObjectVisibleFrom", objectId=new).metadata["actionReturn"]
    assert poses
    c.step(action="TeleportFull", position={"x": -50, "y": 0.9, "z": -50}, forceAction=True, agentId=1)
    for p in poses[:: max(1, len(poses) // 8)]:  # the rule of visible-from is the rule of metadata
        ev = c.step(action="TeleportFull", position=p, rotation=p["rotation"], horizon=p["horizon"])
        assert ev.events[0].get_object(new)["visible"]
    centre = ev.events[0].get_object(new)["position"]
    ev = c.step(action="TeleportObject", objectId=new, position={**centre, "y": centre["y"] + 1.0})
    assert ev.metadata["lastActionSuccess"], ev.metadata["errorMessage"]
    assert ev.events[0].get_object(new)["position"]["y"] == pytest.approx(centre["y"] + 1.0)
    spot = c.step(action="CreateObjectOnFloor", objectType="Box", position={"x": -3, "z": -3})
    assert not spot.metadata["lastActionSuccess"]


def test_a_created_tv_keeps_the_scene_tvs_shape_however_many_came_before():
    """The template is the scene's own TV, not the last placed copy (whose rounding would drift)."""
    c = EmbeddedController(scene="FloorPlan207", seed=0, width=32, height=32)

    def size(o: dict) -> tuple[float, float, float]:
        """Width, height, depth in the TV's own frame (a quarter turn swaps x and z)."""
        x, y, z = (round(o["axisAlignedBoundingBox"]["size"][k], 6) for k in "xyz")
        return (x, y, z) if o["rotation"]["y"] in (0.0, 180.0) else (z, y, x)

    sizes = set()
    for seed in range(40):
        c.step(action="DisableAllObjectsOfType", objectType="Television")
        ev = c.step(action="CreateObjectOnFloor", objectType="Television", seed=seed)
        assert ev.metadata["lastActionSuccess"], ev.metadata["errorMessage"]
        (tv,) = [o for o in ev.metadata["objects"] if o["objectType"] == "Television"]
        sizes.add(size(tv))
    own = next(o for o in c.scene.objects if o.object_type == "Television")
    b = own.box
    x, y, z = (round(hi - lo, 6) for lo, hi in zip(b[:3], b[3:], strict=True))
    assert sizes == {(x, y, z) if own.rotation in (0.0, 180.0) else (z, y, x)}  # all the scene TV's shape
