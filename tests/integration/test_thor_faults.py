"""What a first run on a real AI2-THOR build would hit, through the real ai2thor Controller and the stand-in.

``thor_fake_unity.py`` copies the Unity behaviours at stake (see its docstring): Initialize refusing snapToGrid with
a 30-degree step, an unknown Initialize parameter, a non-kinematic scene TV that settles after TeleportObject, a
probe action that moves an agent, and a process that exits or hangs in the middle of a step.

The crash tests run under a pytest timeout far below ai2thor's 100 s read timeout (``STEP_TIMEOUT_S``): they pass
only if the dead process is noticed without waiting for it.
"""

from __future__ import annotations

import stat
import sys
import threading
from pathlib import Path

import pytest

from colman.config import SimConfig
from colman.errors import BackendError
from colman.sim.thor import ThorBackend, controller_kwargs
from colman.sim.thor_start import STEP_TIMEOUT_S, ThorBuild

FAKE = Path(__file__).with_name("thor_fake_unity.py")
TV = "Television|+00.00|+00.50|+01.50"
CRASH_TIMEOUT_S = 30  # well below STEP_TIMEOUT_S


def start(tmp_path, monkeypatch, actions: str = "", init_params=None, **cfg) -> ThorBackend:
    tmp_path.mkdir(parents=True, exist_ok=True)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("COLMAN_FAKE_THOR_ACTIONS", actions)
    exe = tmp_path / "fake-unity"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{FAKE}" "$@"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    sim = SimConfig(backend="ai2thor", size=48, thor_render_size=64, thor_start_timeout=30, **cfg)
    return ThorBackend(sim, build=ThorBuild(exe, "CloudRendering"), preflight=False, init_params=init_params)


@pytest.fixture
def thor(tmp_path, monkeypatch):
    backend = start(tmp_path, monkeypatch)
    yield backend
    backend.stop()


def tv_y(event) -> float:
    (tv,) = [o for o in event.metadata["objects"] if o["objectId"] == TV]
    return float(tv["position"]["y"])


# ---------------------------------------------------------------- snapToGrid and the collection turn step


def test_snap_to_grid_is_sent_only_where_the_turn_step_allows_it():
    assert controller_kwargs(SimConfig(backend="ai2thor", rotate_step=90))["snapToGrid"] is True
    for step in (15, 30, 45):  # Unity's default is True, so False must be sent, not left out
        assert controller_kwargs(SimConfig(backend="ai2thor", rotate_step=step))["snapToGrid"] is False


def test_collection_turn_step_starts_and_turns_by_30_degrees(tmp_path, monkeypatch):
    backend = start(tmp_path, monkeypatch, rotate_step=30)  # what `colman collect` runs with (360 // 12)
    try:
        e = backend.step(action="RotateRight", degrees=30.0, agentId=0)
        assert e.metadata["lastActionSuccess"] and e.metadata["agent"]["rotation"]["y"] == 30.0
    finally:
        backend.stop()


def test_snap_to_grid_with_a_30_degree_step_is_refused_before_unity_starts(tmp_path, monkeypatch):
    with pytest.raises(BackendError) as err:
        start(tmp_path, monkeypatch, rotate_step=30, init_params={"snapToGrid": True})
    assert "refuses snapToGrid=True with rotateStepDegrees=30" in str(err.value)
    assert not (tmp_path / ".ai2thor" / "log").exists()  # no Unity process was launched


# ---------------------------------------------------------------- a Unity process that dies during a step


@pytest.mark.timeout(CRASH_TIMEOUT_S)
def test_unity_exiting_mid_step_is_reported_at_once_and_the_backend_stays_dead(thor):
    assert STEP_TIMEOUT_S > 3 * CRASH_TIMEOUT_S
    thor.step(action="MoveAhead", agentId=0)
    with pytest.raises(BackendError) as err:
        thor.step(action="ColmanFakeExit", code=3)
    message = str(err.value)
    assert "Unity process exited with code 3 during ColmanFakeExit" in message and "\n" not in message
    assert "start a new backend" in message
    with pytest.raises(BackendError) as again:  # never the previous event as if the step had worked
        thor.step(action="MoveAhead", agentId=0)
    assert "stopped working earlier" in str(again.value) and "exited with code 3" in str(again.value)


@pytest.mark.timeout(CRASH_TIMEOUT_S)
def test_unity_killed_while_it_hangs_in_a_step_is_reported_with_its_signal(thor):
    proc = thor._controller.server.unity_proc
    killer = threading.Timer(0.5, proc.kill)
    killer.start()
    try:
        with pytest.raises(BackendError) as err:
            thor.step(action="ColmanFakeHang")
    finally:
        killer.cancel()
    assert "Unity process was killed by SIGKILL (-9)" in str(err.value) and "ColmanFakeHang" in str(err.value)


def test_a_unity_process_that_hangs_costs_the_read_timeout_and_is_stopped(thor):
    thor._controller.server.timeout = 1.0  # ai2thor's read timeout (100 s as colman sets it)
    proc = thor._controller.server.unity_proc
    with pytest.raises(BackendError) as err:
        thor.step(action="ColmanFakeHang")
    assert "Unity process did not answer ColmanFakeHang within 1 s (it hung, and was stopped)" in str(err.value)
    assert proc.wait(10) is not None  # killed, not left sleeping
    with pytest.raises(BackendError):
        thor.step(action="Pass", agentId=0)


def test_a_step_after_ai2thor_stopped_its_server_raises_instead_of_returning_the_last_event(thor):
    thor._controller.server.stop()  # what ai2thor does itself after any failed read
    with pytest.raises(BackendError) as err:
        thor.step(action="RotateRight", agentId=0)
    assert "RotateRight" in str(err.value)
    with pytest.raises(BackendError):
        thor.step(action="RotateRight", agentId=0)


def test_refused_actions_still_come_back_as_failed_events(thor):
    e = thor.step(action="TeleportObject")  # MissingArguments: ai2thor raises ValueError with Unity's answer
    assert e.metadata["lastActionSuccess"] is False and e.metadata["lastAction"] == "TeleportObject"
    assert thor.step(action="RotateRight", agentId=0).metadata["lastActionSuccess"]  # the backend still works


# ---------------------------------------------------------------- the lift, the probe, reset errors


def test_lifting_the_scenes_own_tv_holds(thor):
    e = thor.reset("FloorPlan201")  # a static scene: the TV colman lifts is the scene's own, not kinematic
    y0 = tv_y(e)
    tv = next(o for o in e.metadata["objects"] if o["objectId"] == TV)
    lifted = {**tv["position"], "y": y0 + 1.0}
    e = thor.step(action="TeleportObject", objectId=TV, position=lifted)
    assert tv_y(e) == pytest.approx(y0 + 1.0)
    for _ in range(3):
        e = thor.step(action="Pass", agentId=0)
        assert tv_y(e) == pytest.approx(y0 + 1.0)
    thor.reset("FloorPlan201")  # what the fake does without forceKinematic, which colman sends by default:
    e = thor.step(action="TeleportObject", objectId=TV, position=lifted, forceKinematic=False)
    assert tv_y(e) == pytest.approx(y0)


def test_probing_the_builds_actions_does_not_move_the_agents(tmp_path, monkeypatch):
    backend = start(tmp_path, monkeypatch, "RandomlyCreateAndPlaceObjectOnFloor")
    try:
        assert "RandomlyCreateAndPlaceObjectOnFloor" in backend.capabilities
        starts = [ev.metadata["agent"]["position"] for ev in backend.last_event.events]
        assert [(p["x"], p["z"]) for p in starts] == [(-1.0, -1.0), (1.0, -1.0)]  # where Initialize put them
    finally:
        backend.stop()


def test_reset_tells_a_missing_scene_and_a_refused_initialize_from_a_dead_unity(tmp_path, monkeypatch):
    backend = start(tmp_path / "a", monkeypatch)
    try:
        with pytest.raises(BackendError) as err:
            backend.reset("FloorPlan999")
        assert "this AI2-THOR build has no scene FloorPlan999" in str(err.value)
        with pytest.raises(BackendError) as err:  # ai2thor raises ValueError (InvalidArgument)
            backend.reset("FloorPlan202", colmanNoSuchParameter=1)
        assert "refused the settings when loading FloorPlan202" in str(err.value)
        assert "unknown parameter colmanNoSuchParameter" in str(err.value) and "cannot load" not in str(err.value)
    finally:
        backend.stop()
    backend = start(tmp_path / "b", monkeypatch)
    try:
        with pytest.raises(BackendError) as err:  # ai2thor raises RuntimeError (raise_for_failure)
            backend.reset("FloorPlan202", snapToGrid=True, rotateStepDegrees=30.0)
        assert "refused the settings" in str(err.value) and "'snapToGrid': 'True' is not supported" in str(err.value)
        assert "crashed" not in str(err.value) and "Unity process" not in str(err.value)
    finally:
        backend.stop()


def test_start_up_refusal_names_unitys_message(tmp_path, monkeypatch):
    with pytest.raises(BackendError) as err:
        start(tmp_path, monkeypatch, init_params={"colmanNoSuchParameter": 1})
    assert "AI2-THOR refused colman's start-up settings (Initialize: unknown parameter colmanNoSuchParameter)" in str(
        err.value
    )
