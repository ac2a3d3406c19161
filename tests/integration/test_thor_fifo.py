"""The AI2-THOR backend end to end through the real ai2thor 5.0.0 Controller and FIFO server.

Unity is replaced by ``thor_fake_unity.py`` (a 9 x 9 grid room speaking ai2thor's FIFO wire format), so this checks
colman's adapter and ai2thor's own client code together: start-up, the action probe, event conversion, the
emulated Cordial Sync actions (both the build's own action and colman's fallback) and crash handling. It does not
check AI2-THOR's physics or rendering; the backend contract tests do that where a real build exists.
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import numpy as np
import pytest

from colman.config import SimConfig
from colman.errors import BackendError
from colman.sim.thor import ThorBackend, apply_overrides, controller_kwargs
from colman.sim.thor_start import ThorBuild

FAKE = Path(__file__).with_name("thor_fake_unity.py")
TV = "Television|+00.00|+00.50|+01.50"


def fake_build(tmp_path: Path) -> ThorBuild:
    exe = tmp_path / "fake-unity"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{FAKE}" "$@"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return ThorBuild(exe, "CloudRendering")


def start(tmp_path, monkeypatch, actions: str = "", **cfg) -> ThorBackend:
    tmp_path.mkdir(parents=True, exist_ok=True)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("COLMAN_FAKE_THOR_ACTIONS", actions)
    sim = SimConfig(backend="ai2thor", size=48, thor_render_size=64, thor_start_timeout=30, **cfg)
    return ThorBackend(sim, build=fake_build(tmp_path), preflight=False)


@pytest.fixture
def thor(tmp_path, monkeypatch):
    backend = start(tmp_path, monkeypatch)
    yield backend
    backend.stop()


def tv_of(event) -> dict | None:
    return next((o for o in event.metadata["objects"] if o["objectType"] == "Television"), None)


def test_start_probe_and_event_shape(thor):
    # the fake has none of the custom actions and no Pass: all must be found missing
    assert thor.capabilities == frozenset({"DisableObject", "EnableObject", "RemoveFromScene"})
    e = thor.last_event
    assert len(e.events) == 2
    assert all(ev.frame.shape == (48, 48, 3) and ev.frame.dtype == np.uint8 for ev in e.events)
    assert e.metadata["sceneName"] == "FloorPlan201"
    assert all(ev.metadata["agent"]["cameraHorizon"] == 0.0 for ev in e.events)  # the fake starts at 30


def test_steps_go_to_the_named_agent_and_failures_do_not_raise(thor):
    e = thor.step(action="RotateRight", agentId=1)
    assert e.metadata["agentId"] == 1 and e.metadata["agent"]["rotation"]["y"] == 90.0
    assert e.events[0].metadata["agent"]["rotation"]["y"] == 0.0
    e = thor.step({"action": "MoveBack", "agentId": 0})  # off the grid from the start corner
    assert e.metadata["lastActionSuccess"] is False and e.metadata["agent"]["position"]["z"] == -1.0
    e = thor.step(action="NoSuchAction")
    assert e.metadata["lastActionSuccess"] is False and e.metadata["errorMessage"] == "Invalid action: NoSuchAction"
    e = thor.step(action="TeleportObject")  # missing objectId: ai2thor raises ValueError, colman reports it
    assert e.metadata["lastActionSuccess"] is False
    e = thor.step(action="Pass", agentId=1)  # emulated with Done
    assert e.metadata["lastAction"] == "Pass" and e.metadata["lastActionSuccess"] is True


def test_masks_follow_visibility_and_are_resized(thor):
    e = thor.step(action="TeleportFull", position={"x": 0.0, "y": 0.9, "z": 0.5}, rotation={"y": 0}, horizon=0,
                  standing=True, agentId=0)  # fmt: skip
    assert e.metadata["lastActionSuccess"] and tv_of(e)["visible"]
    mask = e.events[0].instance_masks[TV]
    assert mask.shape == (48, 48)
    x1, y1, x2, y2 = e.events[0].instance_detections2D[TV]
    # the fake paints rows 12-31 and columns 19-43 of its 64 x 64 view; at 48 the nearest-sampled box is
    # rows 9-23 ((9 + 0.5) * 64 / 48 = 12.7 -> 12; 24.5 * 4 / 3 = 32.7 is outside) and columns 14-32
    assert (x1, y1, x2, y2) == (14, 9, 32, 23)
    assert TV not in e.events[1].instance_masks  # agent 1 looks away


@pytest.mark.parametrize("actions", ["", "DisableAllObjectsOfType,GetInteractablePoses"])
def test_furnlift_episode_setup_with_and_without_the_builds_own_actions(tmp_path, monkeypatch, actions):
    backend = start(tmp_path, monkeypatch, actions)
    try:
        expected = {"DisableObject", "EnableObject", "RemoveFromScene", *filter(None, actions.split(","))}
        assert backend.capabilities == expected
        e = backend.step(action="DisableAllObjectsOfType", objectType="Television")
        assert e.metadata["lastActionSuccess"] and tv_of(e) is None and tv_of(e.events[1]) is None
        e = backend.step(action="CreateObjectOnFloor", objectType="Television")
        assert e.metadata["lastActionSuccess"], e.metadata["errorMessage"]
        assert e.metadata["actionReturn"] == TV
        tv = tv_of(e)
        assert tv is not None and tv["position"]["y"] == pytest.approx(0.31)  # pivot 0.3 above the floor, +1 cm
        agents = [ev.metadata["agent"]["position"] for ev in e.events]
        assert all(abs(tv["position"]["x"] - a["x"]) + abs(tv["position"]["z"] - a["z"]) >= 0.5 for a in agents)
        home = e.events[0].metadata["agent"]
        e = backend.step(action="GetPositionsObjectVisibleFrom", objectId=TV)
        poses = e.metadata["actionReturn"]
        assert e.metadata["lastActionSuccess"] and len(poses) > 0
        assert e.events[0].metadata["agent"]["position"] == home["position"]  # the agent is back where it was
        for pose in poses[:5]:  # the TV is visible from every returned pose
            e = backend.step(action="TeleportFull", position={k: pose[k] for k in "xyz"},
                             rotation={"y": pose["rotation"]}, horizon=pose["horizon"], standing=True, agentId=0)  # fmt: skip
            assert e.metadata["lastActionSuccess"] and tv_of(e)["visible"]
        e = backend.step(action="TeleportObject", objectId=TV, position={"x": tv["position"]["x"], "y": 1.31,
                         "z": tv["position"]["z"]}, rotation={"y": 0}, forceAction=True)  # fmt: skip
        assert tv_of(e)["position"]["y"] == pytest.approx(1.31)
        e = backend.reset("FloorPlan202")
        assert e.metadata["sceneName"] == "FloorPlan202" and tv_of(e)["position"]["z"] == 1.5
    finally:
        backend.stop()


def test_teleport_object_keeps_rotation_and_is_forced_by_default(thor):
    a = thor.last_event.events[0].metadata["agent"]["position"]
    e = thor.step(action="TeleportObject", objectId=TV, position={"x": a["x"], "y": 1.5, "z": a["z"]})
    assert e.metadata["lastActionSuccess"]  # onto agent 0: the fake refuses that unless forced
    assert tv_of(e)["position"]["x"] == a["x"] and tv_of(e)["rotation"]["y"] == 180.0
    e = thor.step(
        action="TeleportObject", objectId=TV, position={"x": a["x"], "y": 1.5, "z": a["z"]}, forceAction=False
    )
    assert e.metadata["lastActionSuccess"] is False


def test_emulated_and_native_visibility_agree(tmp_path, monkeypatch):
    """colman's teleport fallback and the build's GetInteractablePoses find the same poses."""
    found = []
    for i, actions in enumerate(["", "GetInteractablePoses"]):
        backend = start(tmp_path / str(i), monkeypatch, actions)
        try:
            e = backend.step(action="GetPositionsObjectVisibleFrom", objectId=TV)
            found.append(sorted((p["x"], p["z"], p["rotation"]) for p in e.metadata["actionReturn"]))
        finally:
            backend.stop()
    assert found[0] == found[1] and len(found[0]) > 3


def test_unity_crash_mid_run_raises_backend_error(thor):
    proc = thor.unity_process
    proc.kill()
    proc.wait(5)
    with pytest.raises(BackendError) as err:
        thor.step(action="MoveAhead")
    assert "Unity process was killed by SIGKILL (-9)" in str(err.value) and "during MoveAhead" in str(err.value)


def test_stop_ends_the_unity_process(tmp_path, monkeypatch):
    backend = start(tmp_path, monkeypatch)
    proc = backend.unity_process
    backend.stop()
    assert proc.poll() is not None
    with pytest.raises(BackendError):
        backend.step(action="Pass")


if os.name != "posix":  # pragma: no cover
    pytest.skip("ai2thor's FIFO server is POSIX only", allow_module_level=True)


def test_make_backend_overrides_use_ai2thor_names():
    cfg = SimConfig(backend="ai2thor", size=84)
    new, extra = apply_overrides(cfg, {"width": 224, "height": 224, "rotateStepDegrees": 30.0, "cacheMB": 8,
                                       "makeAgentsVisible": False, "snapToGrid": False})  # fmt: skip
    assert (new.size, new.rotate_step, new.visible_agents) == (224, 30, False) and extra == {"snapToGrid": False}
    kwargs = controller_kwargs(new)
    assert kwargs["width"] == 300 and kwargs["rotateStepDegrees"] == 30.0 and kwargs["makeAgentsVisible"] is False
    assert controller_kwargs(SimConfig(backend="ai2thor", size=512))["width"] == 512  # never upsample
    with pytest.raises(BackendError):
        apply_overrides(cfg, {"width": 224, "height": 100})


def test_extra_initialize_parameters_reach_unity(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("COLMAN_FAKE_THOR_ACTIONS", "")
    cfg = SimConfig(backend="ai2thor", size=48, thor_render_size=64)
    backend = ThorBackend(cfg, build=fake_build(tmp_path), preflight=False, init_params={"agentCount": 1})
    try:
        assert len(backend.last_event.events) == 1  # the override won over colman's agentCount=2
    finally:
        backend.stop()
