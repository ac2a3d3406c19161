"""Scene sets and scene-name validation."""

from __future__ import annotations

import pytest

from colman.config import TaskConfig
from colman.errors import ConfigError
from colman.scenes import SCENE_SETS, resolve_scenes, scene_number, split_scenes


def test_sets_are_cordial_syncs_split():
    assert resolve_scenes("living-train") == [f"FloorPlan{i}" for i in range(201, 221)]
    assert resolve_scenes("living-val") == [f"FloorPlan{i}" for i in range(221, 226)]
    assert resolve_scenes("living-test") == [f"FloorPlan{i}" for i in range(226, 231)]
    assert len(resolve_scenes("living")) == 30
    parts = SCENE_SETS["living-train"] + SCENE_SETS["living-val"] + SCENE_SETS["living-test"]
    assert sorted(parts) == sorted(SCENE_SETS["living"]) and len(set(parts)) == 30
    assert split_scenes("test") == resolve_scenes("living-test")


def test_names_sets_mixed_deduplicated_and_normalised():
    assert resolve_scenes("FloorPlan226, floorplan201,FloorPlan226_physics") == ["FloorPlan226", "FloorPlan201"]
    assert resolve_scenes("living-val,FloorPlan221,FloorPlan230")[-1] == "FloorPlan230"
    assert len(resolve_scenes("living-val,FloorPlan221")) == 5
    assert resolve_scenes(["FloorPlan205"]) == ["FloorPlan205"]
    assert scene_number("FloorPlan229") == 229


@pytest.mark.parametrize("bad", ["FloorPlan1", "FloorPlan231", "kitchen", "living-dev", ",", ""])
def test_unknown_scenes_raise_one_line_config_error(bad):
    with pytest.raises(ConfigError) as e:
        resolve_scenes(bad)
    msg = str(e.value)
    assert "\n" not in msg and ("scene" in msg)


def test_task_config_checks_scene_names_when_built():
    assert TaskConfig(scenes="living-test").scenes == "living-test"
    with pytest.raises(ConfigError, match="FloorPlan999"):
        TaskConfig(scenes="FloorPlan999")
    with pytest.raises(ConfigError, match="even"):
        TaskConfig(max_agent_steps=501)
