"""The backend contract: what FurnLift needs from every simulator, checked on each backend alike.

Backends come from ``colman.sim.make_backend(SimConfig(backend=...))``. The embedded simulator always runs; AI2-THOR
runs where a Unity build is available (``COLMAN_THOR_BUILD=/path/to/build`` or ai2thor's cache
``~/.ai2thor/releases/thor-<Platform>-<commit>/``) and the platform can start it, and is skipped with the reason
otherwise. ``ai2thor-fake`` drives the real ai2thor Controller against ``tests/integration/thor_fake_unity.py`` (a grid
room speaking ai2thor's FIFO protocol): it checks colman's adapter and these tests themselves, not AI2-THOR.
Conventions are AI2-THOR's: rotation y = 0 faces +z, 90 faces +x; Move* go one grid step.
"""

from __future__ import annotations

import math
import os
import stat
import sys
from pathlib import Path

import numpy as np
import pytest

from colman.config import SimConfig

SCENE = "FloorPlan201"
SIZE = 64
HEADINGS = {0: (0, 1), 90: (1, 0), 180: (0, -1), 270: (-1, 0)}


FAKE_UNITY = Path(__file__).parents[1] / "integration" / "thor_fake_unity.py"


class Sim:
    """A backend under test plus the config it was made from."""

    def __init__(self, backend, cfg: SimConfig) -> None:
        self.backend, self.cfg = backend, cfg

    @property
    def last_event(self):
        return self.backend.last_event

    def reset(self, scene: str):
        return self.backend.reset(scene)

    def step(self, **kwargs):
        return self.backend.step(**kwargs)


def _config(name: str) -> SimConfig:
    if name == "embedded":
        return SimConfig(backend="embedded", size=SIZE, agents=2)
    extra = {"thor_build": os.environ["COLMAN_THOR_BUILD"]} if "COLMAN_THOR_BUILD" in os.environ else {}
    return SimConfig(backend="ai2thor", size=SIZE, agents=2, **extra)


def _fake_thor(tmp_path_factory, mp: pytest.MonkeyPatch) -> Sim:
    from colman.sim.thor import ThorBackend
    from colman.sim.thor_start import ThorBuild

    home = tmp_path_factory.mktemp("thor-fake-home")
    mp.setenv("HOME", str(home))
    exe = home / "fake-unity"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{FAKE_UNITY}" "$@"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    cfg = SimConfig(backend="ai2thor", size=SIZE, agents=2, thor_render_size=64)
    return Sim(ThorBackend(cfg, build=ThorBuild(exe, "Linux64"), preflight=False), cfg)


def _thor_skip_reason(cfg: SimConfig) -> str | None:
    from colman.sim.thor_start import missing_requirements, resolve_build

    missing = missing_requirements(cfg, resolve_build(cfg))
    return "AI2-THOR cannot run here: missing " + "; ".join(missing) if missing else None


def _make(cfg: SimConfig):
    try:
        from colman.sim import make_backend
    except ImportError:
        make_backend = None
    if make_backend is not None:
        return make_backend(cfg)
    if cfg.backend == "ai2thor":  # until colman.sim.make_backend exists
        from colman.sim.thor import ThorBackend

        return ThorBackend(cfg)
    pytest.skip("colman.sim.make_backend is not built yet")


@pytest.fixture(scope="module", params=["embedded", "ai2thor", "ai2thor-fake"])
def backend(request, tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        if request.param == "ai2thor-fake":
            mp.setenv("DISPLAY", ":0")  # the fake runs as a Linux64 build, and ai2thor wants a display name for those
            sim = _fake_thor(tmp_path_factory, mp)
        else:
            cfg = _config(request.param)
            if request.param == "ai2thor" and (reason := _thor_skip_reason(cfg)):
                pytest.skip(reason)
            sim = Sim(_make(cfg), cfg)
        yield sim
        sim.backend.stop()


@pytest.fixture
def fresh(backend):
    backend.reset(SCENE)
    return backend


def agent(event, i: int = 0) -> dict:
    return event.events[i].metadata["agent"]


def pos_key(p: dict, grid: float) -> tuple[int, int]:
    return round(p["x"] / grid), round(p["z"] / grid)


def reachable(b) -> list[dict]:
    e = b.step(action="GetReachablePositions", agentId=0)
    assert e.metadata["lastActionSuccess"], e.metadata.get("errorMessage")
    return list(e.metadata["actionReturn"])


def teleport(b, p: dict, rot: float, i: int = 0):
    return b.step(action="TeleportFull", position={"x": p["x"], "y": p["y"], "z": p["z"]}, rotation={"y": rot},
                  horizon=b.cfg.horizon, standing=True, agentId=i)  # fmt: skip


def park_other_agent(b, points: list[dict], avoid: list[dict]) -> None:
    """Put agent 1 at a reachable spot at least 4 grid steps from every point in ``avoid``."""
    g = b.cfg.grid_size
    for p in points:
        if all(abs(p["x"] - a["x"]) + abs(p["z"] - a["z"]) >= 4 * g - 1e-6 for a in avoid):
            if teleport(b, p, 0, i=1).metadata["lastActionSuccess"]:
                return
    pytest.fail("no spot to park agent 1 away from the test positions")


def test_reset_gives_one_event_per_agent_in_thor_shape(fresh):
    e = fresh.last_event
    assert len(e.events) == 2 and e.metadata["sceneName"] == SCENE
    for ev in e.events:
        assert ev.frame.shape == (SIZE, SIZE, 3) and ev.frame.dtype == np.uint8
        a = ev.metadata["agent"]
        assert set(a["position"]) >= {"x", "y", "z"} and "y" in a["rotation"]
        assert a["cameraHorizon"] == pytest.approx(fresh.cfg.horizon, abs=1e-3)
        assert ev.metadata["objects"], "a living room has objects"
        for o in ev.metadata["objects"]:
            assert {"objectId", "objectType", "position", "visible", "distance", "axisAlignedBoundingBox"} <= set(o)
            assert {"center", "size"} <= set(o["axisAlignedBoundingBox"])
    assert any(o["objectType"] == "Television" for o in e.metadata["objects"])


def test_reachable_positions_lie_on_the_grid(fresh):
    points = reachable(fresh)
    g = fresh.cfg.grid_size
    assert len(points) > 20
    x0, z0 = points[0]["x"], points[0]["z"]
    for p in points:
        assert abs((p["x"] - x0) / g - round((p["x"] - x0) / g)) < 1e-2
        assert abs((p["z"] - z0) / g - round((p["z"] - z0) / g)) < 1e-2


def test_teleport_and_rotations(fresh):
    points = reachable(fresh)
    park_other_agent(fresh, points[::-1], [points[0]])
    e = teleport(fresh, points[0], 90)
    assert e.metadata["lastActionSuccess"], e.metadata.get("errorMessage")
    a = agent(e)
    assert a["position"]["x"] == pytest.approx(points[0]["x"], abs=1e-2)
    assert a["position"]["z"] == pytest.approx(points[0]["z"], abs=1e-2)
    assert a["rotation"]["y"] % 360 == pytest.approx(90, abs=1e-2)
    before = e.events[0].frame.copy()
    step = fresh.cfg.rotate_step
    e = fresh.step(action="RotateRight", agentId=0)
    assert e.metadata["lastActionSuccess"] and agent(e)["rotation"]["y"] % 360 == pytest.approx((90 + step) % 360)
    assert not np.array_equal(before, e.events[0].frame), "turning changes the view"
    e = fresh.step(action="RotateLeft", agentId=0)
    assert agent(e)["rotation"]["y"] % 360 == pytest.approx(90, abs=1e-2)


def _neighbour_cases(points: list[dict], g: float) -> tuple[tuple, tuple]:
    """(a free move, a blocked move): (point, heading, neighbour or None)."""
    keys = {pos_key(p, g): p for p in points}
    free = blocked = None
    for p in points:
        k = pos_key(p, g)
        for rot, (dx, dz) in HEADINGS.items():
            n = keys.get((k[0] + dx, k[1] + dz))
            if n is not None and free is None:
                free = (p, rot, n)
            if n is None and blocked is None:
                blocked = (p, rot, None)
        if free and blocked:
            return free, blocked
    pytest.fail("the scene has no free and blocked moves")


def test_move_ahead_goes_one_step_or_fails_in_place(fresh):
    points = reachable(fresh)
    g = fresh.cfg.grid_size
    free, blocked = _neighbour_cases(points, g)
    park_other_agent(fresh, points[::-1], [free[0], free[2], blocked[0]])
    assert teleport(fresh, free[0], free[1]).metadata["lastActionSuccess"]
    e = fresh.step(action="MoveAhead", agentId=0)
    assert e.metadata["lastActionSuccess"], e.metadata.get("errorMessage")
    assert pos_key(agent(e)["position"], g) == pos_key(free[2], g)
    assert teleport(fresh, blocked[0], blocked[1]).metadata["lastActionSuccess"]
    e = fresh.step(action="MoveAhead", agentId=0)
    assert e.metadata["lastActionSuccess"] is False and e.metadata.get("errorMessage")
    assert pos_key(agent(e)["position"], g) == pos_key(blocked[0], g)


def test_agents_block_each_other(fresh):
    points = reachable(fresh)
    g = fresh.cfg.grid_size
    p, rot, n = _neighbour_cases(points, g)[0]
    assert teleport(fresh, n, 0, i=1).metadata["lastActionSuccess"]
    assert teleport(fresh, p, rot, i=0).metadata["lastActionSuccess"]
    e = fresh.step(action="MoveAhead", agentId=0)
    assert e.metadata["lastActionSuccess"] is False
    assert pos_key(agent(e)["position"], g) == pos_key(p, g)


def test_pass_and_per_agent_metadata(fresh):
    def where(event) -> list[float]:
        return [agent(event, i)["position"][k] for i in range(2) for k in "xyz"]

    before = where(fresh.last_event)
    e = fresh.step(action="Pass", agentId=0)
    assert e.metadata["lastActionSuccess"]
    assert where(e) == pytest.approx(before)
    rot0 = agent(e, 0)["rotation"]["y"]
    e = fresh.step(action="RotateRight", agentId=1)
    assert e.metadata["agent"] == agent(e, 1) and agent(e, 0)["rotation"]["y"] == pytest.approx(rot0)


def _tv(event, i: int = 0) -> list[dict]:
    return [o for o in event.events[i].metadata["objects"] if o["objectType"] == "Television"]


def test_dynamic_tv_chain(fresh):
    """DisableAllObjectsOfType -> CreateObjectOnFloor -> GetPositionsObjectVisibleFrom -> TeleportObject (lift)."""
    e = fresh.step(action="DisableAllObjectsOfType", objectType="Television", agentId=0)
    assert e.metadata["lastActionSuccess"] and not _tv(e, 0) and not _tv(e, 1)
    e = fresh.step(action="CreateObjectOnFloor", objectType="Television", agentId=0)
    assert e.metadata["lastActionSuccess"], e.metadata.get("errorMessage")
    tv_id = e.metadata["actionReturn"]
    (tv,) = [o for o in _tv(e) if o["objectId"] == tv_id]
    e = fresh.step(action="GetPositionsObjectVisibleFrom", objectId=tv_id, agentId=0)
    poses = e.metadata["actionReturn"]
    assert e.metadata["lastActionSuccess"] and poses
    assert all({"x", "y", "z", "rotation", "horizon"} <= set(p) for p in poses)
    park_other_agent(fresh, reachable(fresh)[::-1], poses[:1])
    pose = poses[0]
    e = fresh.step(action="TeleportFull", position={k: pose[k] for k in "xyz"}, rotation={"y": pose["rotation"]},
                   horizon=pose["horizon"], standing=True, agentId=0)  # fmt: skip
    assert e.metadata["lastActionSuccess"]
    assert [o["visible"] for o in _tv(e) if o["objectId"] == tv_id] == [True]
    lifted = {"x": tv["position"]["x"], "y": tv["position"]["y"] + 1.0, "z": tv["position"]["z"]}
    e = fresh.step(action="TeleportObject", objectId=tv_id, position=lifted, agentId=0)
    assert e.metadata["lastActionSuccess"], e.metadata.get("errorMessage")
    (after,) = [o for o in _tv(e) if o["objectId"] == tv_id]
    assert after["position"]["y"] == pytest.approx(lifted["y"], abs=0.05)


def test_a_lifted_scene_tv_stays_lifted(fresh):
    """A static scene's own TV, lifted as FurnLift lifts it, is still up a few steps later (AI2-THOR: kinematic)."""
    (tv,) = _tv(fresh.last_event)[:1]
    lifted = {"x": tv["position"]["x"], "y": tv["position"]["y"] + 1.0, "z": tv["position"]["z"]}
    e = fresh.step(action="TeleportObject", objectId=tv["objectId"], position=lifted, agentId=0)
    assert e.metadata["lastActionSuccess"], e.metadata.get("errorMessage")
    for _ in range(3):
        e = fresh.step(action="Pass", agentId=0)
        (after,) = [o for o in _tv(e) if o["objectId"] == tv["objectId"]]
        assert after["position"]["y"] == pytest.approx(lifted["y"], abs=0.05)


def test_masks_and_detections_agree(fresh):
    points = reachable(fresh)
    tv = _tv(fresh.last_event)[0]
    near = min(points, key=lambda p: math.hypot(p["x"] - tv["position"]["x"], p["z"] - tv["position"]["z"]))
    park_other_agent(fresh, points[::-1], [near])
    seen = 0
    for rot in HEADINGS:
        e = teleport(fresh, near, rot)
        ev = e.events[0]
        ids = {o["objectId"] for o in ev.metadata["objects"]}
        for object_id, mask in ev.instance_masks.items():
            assert object_id in ids and mask.shape == (SIZE, SIZE) and mask.dtype == bool
            if not mask.any():
                continue
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            assert tuple(ev.instance_detections2D[object_id]) == (cols[0], rows[0], cols[-1], rows[-1])
            seen += 1
    assert seen > 0, "some object covers pixels of some view"
