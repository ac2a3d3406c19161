"""The simulator's fast paths give exactly what the straightforward renderer and the plain computations give.

Sprites (the TV, other agents), the few-part slab test, the level-camera projection, the histogram 2D boxes,
memoised metadata lists, snapshot reuse and the free-area memo are speed-ups only: every test here compares a
fast path with the naive or the unmemoised result for equality (no timing).
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from colman.sim.embedded import EmbeddedController
from colman.sim.embedded.controller.table import BODY_BASE
from colman.sim.embedded.controller.world import CAMERA_HEIGHT, agent_parts
from colman.sim.embedded.geometry import components, free_cells
from colman.sim.embedded.rendering.buffers import Parts
from colman.sim.embedded.rendering.camera import Camera
from colman.sim.embedded.rendering.render import render_naive
from colman.sim.embedded.rendering.sprites import offsets

MOVES = ("MoveAhead", "RotateLeft", "RotateRight", "Pass")


def _naive(c: EmbeddedController, e) -> object:  # noqa: ANN001
    """Everything at once (static parts, the TV, the other agents' bodies) through render_naive."""
    snap, k = e._snap, e._agent
    pose = snap.poses[k]
    others = [agent_parts(j, p) for j, p in enumerate(snap.poses) if j != k] if snap.visible_agents else []
    parts = Parts.concat([snap.table.static_parts, snap.table.moving_parts, *others])
    return render_naive(c.renderer, pose.eye(), pose.rotation, pose.horizon, parts)


def _check_exact(c: EmbeddedController, ev) -> int:  # noqa: ANN001
    """Assert every agent's frame, depth, ids and visibility equal the naive render; return agent pixels seen."""
    seen = 0
    for e in ev.events:
        ref = _naive(c, e)
        ids = e.instance_segmentation_frame
        assert np.array_equal(ids, ref.ids)
        assert np.array_equal(e.depth_frame, ref.depth)
        assert np.array_equal(e.frame, ref.rgb)
        snap = e._snap
        dist = snap.distances(snap.poses[e._agent])
        counts = ref.counts[np.minimum(snap.table.ids, len(ref.counts) - 1)]
        visible = (counts > 0) & (dist <= snap.visibility_distance)
        assert [o["visible"] for o in e.metadata["objects"]] == visible.tolist()
        seen += int(((ids >= BODY_BASE) & (ids < BODY_BASE + 12)).sum())
    return seen


def _episode_start(c: EmbeddedController, rng: random.Random, seed: int) -> None:
    c.step(action="DisableAllObjectsOfType", objectType="Television")
    assert c.step(action="CreateObjectOnFloor", objectType="Television", seed=seed).metadata["lastActionSuccess"]
    for agent in range(len(c.poses)):
        for _ in range(20):
            i, j = rng.choice(c.reachable_cells())
            pos = {"x": i * c.grid, "y": 0.9, "z": j * c.grid}
            if c.step(action="TeleportFull", position=pos, rotation=rng.choice((0, 90, 180, 270)), horizon=0,
                      agentId=agent).metadata["lastActionSuccess"]:  # fmt: skip
                break


def test_furnlift_stepping_equals_a_full_naive_render_exactly():
    """Dynamic TVs, moving agents, cached views, TV layers and agent sprites reused across episodes."""
    c = EmbeddedController(scene="FloorPlan203", seed=0, width=48, height=48)
    rng = random.Random(3)
    agent_pixels = 0
    for episode in range(3):
        _episode_start(c, rng, episode)
        for _ in range(40):
            c.step(action=rng.choice(MOVES), agentId=0)
            agent_pixels += _check_exact(c, c.step(action=rng.choice(MOVES), agentId=1))
    assert len(c.cache.agent_sprites) > 0


def test_a_static_scenes_tv_sprites_are_kept_across_episodes_and_stay_exact():
    """The scene's own TV comes back every episode: its sprites are reused, frames equal the naive render."""
    c = EmbeddedController(scene="FloorPlan207", seed=0, width=40, height=40)
    ev = c.step(action="GetPositionsObjectVisibleFrom", objectId=c.scene.television.object_id)
    seen_from = ev.metadata["actionReturn"][::7][:12]
    moves = [random.Random(11).choice(MOVES) for _ in range(len(seen_from))]

    def episode() -> tuple[int, int]:
        c.reset("FloorPlan207", seed=5)  # the same poses every episode
        before, tv_pixels = len(c.cache.tv_sprites), 0
        for p, m in zip(seen_from, moves, strict=True):
            c.step(action="TeleportFull", position=p, rotation=p["rotation"], horizon=0)
            ev = c.step(action=m, agentId=1)
            _check_exact(c, ev)
            tv_pixels += sum(int(np.isin(e.instance_segmentation_frame, c.table.moving_parts.ids).sum())
                             for e in ev.events)  # fmt: skip
        return len(c.cache.tv_sprites) - before, tv_pixels

    episode()  # the content is now known to the process (if an earlier test had not made it known already)
    _, tv_pixels = episode()
    assert len(c.cache.tv_sprites) > 0
    again, tv_pixels_again = episode()
    assert tv_pixels > 0 and tv_pixels_again == tv_pixels  # the TV was in view
    assert again == 0  # every TV sprite of the replayed episode came from the store (a miss would have added one)
    c.step(action="DisableAllObjectsOfType", objectType="Television")
    assert c.step(action="CreateObjectOnFloor", objectType="Television", seed=9).metadata["lastActionSuccess"]
    before = len(c.cache.tv_sprites)
    for p in seen_from:
        _check_exact(c, c.step(action="TeleportFull", position=p, rotation=p["rotation"], horizon=0))
    assert len(c.cache.tv_sprites) == before  # a new TV placement is met once: its sprites are not kept


def test_agents_close_together_and_pitched_cameras_equal_the_naive_render():
    """Bodies filling the view, bodies reaching behind the camera, three agents, a pitched camera, 30-degree turns."""
    c = EmbeddedController(scene="FloorPlan214", seed=1, width=40, height=40, rotateStepDegrees=30.0)
    rng = random.Random(7)
    cells = c.reachable_cells()
    agent_pixels = 0
    for _ in range(60):
        i, j = rng.choice(cells)
        r = rng.choice((0, 30, 90, 180, 270))
        c.step(action="TeleportFull", position={"x": i * 0.25, "y": 0.9, "z": j * 0.25}, rotation=r, horizon=0)
        a, d = np.radians(r), rng.choice((0.25, 0.5, 0.75))
        p1 = {"x": round(i * 0.25 + np.sin(a) * d + rng.choice((-0.25, 0.0, 0.25)), 2), "y": 0.9,
              "z": round(j * 0.25 + np.cos(a) * d, 2)}  # fmt: skip
        agent_pixels += _check_exact(c, c.step(action="TeleportFull", position=p1, rotation=rng.choice((0, 90, 270)),
                                               horizon=0, agentId=1))  # fmt: skip
    assert agent_pixels > 1000  # bodies were in view, some of them large
    c = EmbeddedController(scene="FloorPlan206", seed=3, width=32, height=24, agentCount=3, horizon=30.0)
    for _ in range(40):
        act = rng.choice(("MoveAhead", "MoveLeft", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Pass"))
        _check_exact(c, c.step(action=act, agentId=rng.randrange(3)))


def test_agent_sprites_depend_only_on_the_relative_pose():
    """On the grid a body's float32 offsets are exact: one sprite per relative pose serves every spot, exactly."""
    c = EmbeddedController(scene="FloorPlan201", seed=0, width=48, height=48)
    cells = set(c.reachable_cells())
    pairs = [((i, j), (i, j + 2)) for i, j in sorted(cells) if (i, j + 2) in cells and (i, j + 1) in cells]
    grown, keys = [], set()
    for a, b in pairs:
        ev0 = c.step(action="TeleportFull", position={"x": a[0] * 0.25, "y": 0.9, "z": a[1] * 0.25}, rotation=0)
        ev1 = c.step(action="TeleportFull", position={"x": b[0] * 0.25, "y": 0.9, "z": b[1] * 0.25}, rotation=180,
                     agentId=1)  # fmt: skip
        if not (ev0.metadata["lastActionSuccess"] and ev1.metadata["lastActionSuccess"]):
            continue
        before = len(c.cache.agent_sprites)
        assert _check_exact(c, ev1) > 0  # each agent sees the other, and the frames equal a full render
        grown.append(len(c.cache.agent_sprites) - before)
        poses = ev1.events[0]._snap.poses
        keys.add(offsets(agent_parts(1, poses[1]), poses[0].eye()).tobytes())
        if len(grown) >= 12:
            break
    assert len(grown) == 12 and len(keys) == 1  # the same offsets at twelve different spots
    assert grown == [2] + [0] * 11  # two sprites (each agent's view of the other), then only cache hits


@pytest.mark.parametrize("horizon", [0.0, 30.0, -20.0])
def test_few_part_slab_test_equals_the_sequential_z_buffer(horizon):
    """draw_few (all parts at once, nearest wins, ties to the earlier part) = draw() on an empty buffer."""
    c = EmbeddedController(scene="FloorPlan201", seed=0, width=40, height=30, fieldOfView=70.0)
    r, cam = c.renderer, c.camera
    rng = np.random.default_rng(5)
    compared = 0
    for _ in range(300):
        o = np.array([rng.uniform(1, 4), CAMERA_HEIGHT, rng.uniform(1, 4)])
        n = int(rng.integers(1, 5))
        lo = (o + rng.uniform(-1.5, 1.5, (n, 3))).astype(np.float32)
        hi = lo + rng.uniform(0.02, 0.8, (n, 3)).astype(np.float32)
        if rng.random() < 0.3:  # exact ties: a copy of a box, and a box sharing a face
            lo, hi = np.vstack([lo, lo[:1]]), np.vstack([hi, hi[:1]])
        parts = Parts(lo, hi, c.table.ids[2 : 2 + len(lo)].astype(np.int16))  # textured objects' ids
        yaw = float(rng.choice([0.0, 30.0, 90.0, 200.0]))
        rays = cam.rays(yaw, horizon)
        t = np.full((cam.height, cam.width), np.inf, np.float32)
        code = np.full(t.shape, -1, np.int32)
        face = np.zeros(t.shape, np.int8)
        r.draw(rays, o, parts, cam.project_boxes(lo, hi, o, yaw, horizon), t, code, face)
        sp = r.sprite_pixels(o, yaw, horizon, parts)
        covered = np.flatnonzero(code.ravel() >= 0)
        if sp is None:
            assert not len(covered)
            continue
        assert np.array_equal(np.sort(sp.flat), covered)
        order = np.argsort(sp.flat)
        assert np.array_equal(sp.depth[order], t.ravel()[covered])
        assert np.array_equal(sp.ids[order], parts.ids[code.ravel()[covered]])
        with np.errstate(all="ignore"):  # the uncovered pixels are infinitely far; only the covered ones count
            full = r.finish(rays, o, t, code, face, parts)
        assert np.array_equal(sp.rgb[order], full.rgb.reshape(-1, 3)[covered])  # pixel shading = frame shading
        compared += 1
    assert compared > 50


def test_level_projection_and_its_near_plane_clipping_equal_the_general_paths():
    rng = np.random.default_rng(0)
    for cam in (Camera(84, 84, 90.0), Camera(64, 48, 60.0)):
        for _ in range(3000):
            o = np.array([rng.uniform(0, 6), 1.5, rng.uniform(0, 6)])
            lo = (o + rng.uniform(-2, 2, (3, 3))).astype(np.float32)
            hi = lo + rng.uniform(0.01, 1.5, (3, 3)).astype(np.float32)
            yaw = float(rng.choice([0.0, 30.0, 90.0, 270.0, 123.456]))
            level = np.asarray(cam._project_level(lo.tolist(), hi.tolist(), o, yaw, 0.0))
            assert np.array_equal(level, cam._project_many(lo, hi, o, yaw, 0.0))


def test_boxes_equal_the_bounds_of_the_masks_in_order():
    c = EmbeddedController(scene="FloorPlan212", seed=2, width=96, height=72, rotateStepDegrees=30.0)
    for _ in range(12):
        e = c.step(action="RotateRight").events[0]
        masks, boxes = e.instance_masks, e.instance_detections2D
        assert list(boxes) == list(masks) == list(e.instance_counts)
        for oid, m in masks.items():
            rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
            assert boxes[oid] == (cols[0], rows[0], cols[-1], rows[-1])
            assert e.instance_counts[oid] == int(m.sum())


def test_a_step_that_moves_nobody_shares_views_but_not_frames():
    c = EmbeddedController(scene="FloorPlan203", seed=0, width=48, height=48)
    a = c.step(action="Pass")
    fa = a.events[0].frame
    b = c.step(action="Pass", agentId=1)
    assert b.events[0]._snap is a.events[0]._snap  # nobody moved: the same world
    fa[:] = 0  # a caller may draw on its frame
    assert not np.array_equal(b.events[0].frame, fa)
    assert np.array_equal(b.events[0].frame, _naive(c, b.events[0]).rgb)
    moved = c.step(action="RotateLeft")
    assert moved.events[0]._snap is not b.events[0]._snap


def test_metadata_lists_equal_a_plain_build():
    c = EmbeddedController(scene="FloorPlan209", seed=4, width=48, height=48)
    for k in range(30):
        ev = c.step(action=MOVES[k % 3], agentId=k % 2)
        for e in ev.events:
            s = e._snap
            pose = s.poses[e._agent]
            dist = s.distances(pose)
            counts = _naive(c, e).counts
            n = counts[np.minimum(s.table.ids, len(counts) - 1)]
            plain = [{**b, "visible": bool(v), "distance": float(d)}
                     for b, v, d in zip(s.table.meta_base, (n > 0) & (dist <= s.visibility_distance), dist, strict=True)]  # fmt: skip
            assert e.metadata["objects"] == plain
            assert [list(o) for o in e.metadata["objects"]] == [list(o) for o in plain]


def test_cache_mb_zero_keeps_no_views_alive():
    c = EmbeddedController(scene="FloorPlan201", seed=0, width=48, height=48, cacheMB=0, rotateStepDegrees=30.0)
    for _ in range(12):
        e = c.step(action="RotateRight").events[0]
        _ = e.frame, e.metadata, e.instance_masks
    assert not c.table.layer_cache and not c.table.memo_keep and not c.cache.data


def test_free_area_memo_equals_a_fresh_computation():
    c = EmbeddedController(scene="FloorPlan205", seed=0, width=32, height=32)
    rng = random.Random(1)
    for episode in range(4):
        _episode_start(c, rng, episode)
        cells = free_cells(np.asarray(c.scene.floor_rects), c.scene.walls, c.table.obstacles, c.grid)
        assert c.reachable_cells() == sorted(components(cells)[0])
