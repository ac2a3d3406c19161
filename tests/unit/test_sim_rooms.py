"""The map's view of the simulator (colman.sim.rooms): the embedded rooms' geometry, none for AI2-THOR."""

from __future__ import annotations

import numpy as np
import pytest

from colman.errors import ConfigError
from colman.sim.embedded.rooms.catalogue import load_scene
from colman.sim.rooms import agent_rgb, class_rgb, room_geometry, scene_name


def test_embedded_rooms_give_their_walls_outline_and_door():
    room = room_geometry("embedded", "floorplan226")
    scene = load_scene("FloorPlan226")
    assert room is not None and room.name == "FloorPlan226"
    assert room.outline == tuple(scene.outline)
    assert np.array_equal(room.walls, scene.walls) and len(room.walls) == len(room.outline)
    door = scene.structure[0]
    assert room.doors[0] == (door[0], door[2], door[3], door[5])  # x0, z0, x1, z1 of the door's box


def test_ai2thor_has_no_geometry_so_maps_fall_back_to_metadata():
    assert room_geometry("ai2thor", "FloorPlan226") is None
    assert scene_name("ai2thor", "FloorPlan226_physics") == "FloorPlan226_physics"  # AI2-THOR checks its own names


def test_an_unknown_embedded_room_is_one_config_error():
    assert scene_name("embedded", "floorplan201") == "FloorPlan201"
    with pytest.raises(ConfigError, match="unknown embedded scene 'FloorPlan999'"):
        scene_name("embedded", "FloorPlan999")


def test_colours_are_the_renderers_in_8_bit():
    assert agent_rgb(0) == (242, 128, 26) and agent_rgb(4) == agent_rgb(0)  # (0.95, 0.5, 0.1), wrapping round
    assert class_rgb("NoSuchClass") is None and class_rgb("Sofa") is not None
