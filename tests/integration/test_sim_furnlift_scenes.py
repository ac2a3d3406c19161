"""Every embedded room works for FurnLift, through the same entry points the task and the CLI use."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from colman.config import SimConfig
from colman.sim import make_backend
from colman.sim.embedded import EmbeddedController
from colman.sim.embedded.rooms.catalogue import SCENE_NAMES
from colman.sim.protocol import REQUIRED_ACTIONS, Backend, Event, MultiAgentEvent

ROOT = Path(__file__).resolve().parents[2]


def _max_pair_steps(poses: list[dict], grid: float = 0.25) -> int:
    cells = {(round(p["x"] / grid), round(p["z"] / grid)) for p in poses}
    return max((abs(a[0] - b[0]) + abs(a[1] - b[1]) for a in cells for b in cells), default=0)


def test_all_scenes_load_and_have_a_tv_visible_pose_pair_eight_steps_apart():
    c = EmbeddedController(width=84, height=84)
    for name in SCENE_NAMES:
        ev = c.reset(name, seed=0)
        assert ev.metadata["sceneName"] == name and len(ev.events) == 2
        poses = c.step(action="GetPositionsObjectVisibleFrom", objectId=c.scene.television.object_id).metadata[
            "actionReturn"
        ]
        assert _max_pair_steps(poses) >= 8, name


def test_make_backend_speaks_the_protocol_and_knows_every_required_action():
    backend = make_backend(SimConfig(size=32))
    assert isinstance(backend, Backend)
    ev = backend.reset("FloorPlan221")
    assert isinstance(ev, MultiAgentEvent) and all(isinstance(e, Event) for e in ev.events)
    assert ev.events[0].frame.shape == (32, 32, 3) and ev.events[0].depth_frame.shape == (32, 32)
    for action in REQUIRED_ACTIONS:
        msg = backend.step(action=action).metadata["errorMessage"]
        assert "Invalid action" not in msg, action
    assert backend.last_event.metadata["sceneName"] == "FloorPlan221"
    backend.stop()


def test_make_backend_ai2thor_is_lazy():
    pytest.importorskip("colman.sim.thor")
    with pytest.raises(Exception):  # noqa: B017 - without a Unity build it must fail with an error, never hang
        make_backend(SimConfig(backend="ai2thor", thor_build="/nonexistent/thor", thor_start_timeout=1.0))


def test_render_rooms_script_writes_pngs(tmp_path):
    spec = importlib.util.spec_from_file_location("render_rooms", ROOT / "scripts" / "render_rooms.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--scenes", "FloorPlan230", "--size", "48", "--out", str(tmp_path)]) == 0
    from PIL import Image

    views = Image.open(tmp_path / "FloorPlan230_views.png")
    colours = {tuple(px) for px in np.asarray(views.convert("RGB")).reshape(-1, 3)}
    assert views.size == (48 * 2 + 8, 48) and len(colours) > 50
    assert (tmp_path / "FloorPlan230_map.png").stat().st_size > 100
