"""The 30 embedded living rooms: determinism, JSON round trip, furnishing rules."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest

from colman.classes import CLASSES
from colman.errors import ColmanError, DataError
from colman.sim.embedded.geometry import rects_overlap
from colman.sim.embedded.rooms.catalogue import SCENE_NAMES, build_scene, canonical_scene_name, load_scene
from colman.sim.embedded.rooms.scene import WALL_DECOR, Scene

ALL = [load_scene(n) for n in SCENE_NAMES]


def test_same_name_same_scene_in_a_fresh_process_with_another_hash_seed():
    digest = hashlib.sha256(build_scene("FloorPlan207").to_json().encode()).hexdigest()
    code = (
        "import hashlib; from colman.sim.embedded.rooms.catalogue import build_scene; "
        "print(hashlib.sha256(build_scene('FloorPlan207').to_json().encode()).hexdigest())"
    )
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == digest


def test_scenes_differ():
    assert len({s.to_json() for s in ALL}) == 30


def test_json_round_trip_is_exact():
    s = load_scene("FloorPlan212")
    back = Scene.from_json(s.to_json())
    assert back == s and back.to_json() == s.to_json()


def test_bad_json_is_a_data_error():
    with pytest.raises(DataError):
        Scene.from_json("{not json")
    with pytest.raises(DataError):
        Scene.from_json('{"format": "something else"}')


def test_unknown_scene_lists_the_valid_ones():
    with pytest.raises(ColmanError) as err:
        load_scene("FloorPlan1")
    assert "FloorPlan201" in str(err.value) and "FloorPlan230" in str(err.value)
    assert canonical_scene_name("floorplan205_physics") == "FloorPlan205"


@pytest.mark.parametrize("scene", ALL, ids=SCENE_NAMES)
def test_room_rules(scene):
    x0, z0, x1, z1 = scene.bounds
    assert 4.0 <= x1 - x0 <= 8.0 and 4.0 <= z1 - z0 <= 8.0
    types = [o.object_type for o in scene.objects]
    assert all(t in CLASSES for t in types)
    assert types.count("Television") == 1 and types.count("TVStand") == 1 and types.count("Floor") == 1
    assert "Sofa" in types and "Window" in types and len(scene.structure) == 1  # the door
    tv, stand = scene.television, scene.objects_of_type("TVStand")[0]
    assert tv.parent == stand.object_id and tv.box[1] == pytest.approx(stand.box[4])  # the TV stands on the stand
    sofa = scene.objects_of_type("Sofa")[0]
    to_tv = np.subtract(tv.center, sofa.center)[[0, 2]]
    facing = np.array([np.sin(np.radians(sofa.rotation)), np.cos(np.radians(sofa.rotation))])
    assert to_tv @ facing > 0.9 * np.linalg.norm(to_tv)  # the sofa faces the TV
    ids = [o.object_id for o in scene.objects]
    assert len(set(ids)) == len(ids)
    obstacles = [o for o in scene.objects if o.obstacle and o.parent is None]
    for i, a in enumerate(obstacles):  # free-standing furniture never overlaps
        for b in obstacles[i + 1 :]:
            assert not rects_overlap(a.footprint, b.footprint), (a.object_id, b.object_id)
    for o in scene.objects:
        assert o.box[1] >= -0.03 and o.box[4] <= scene.wall_height
        for b in o.parts:  # inside the room (one of its floor rectangles)
            assert any(r[0] - 1e-6 <= b[0] and b[3] <= r[2] + 1e-6 and r[1] - 1e-6 <= b[2] and b[5] <= r[3] + 1e-6
                       for r in scene.floor_rects), o.object_id  # fmt: skip
        if o.object_type in WALL_DECOR:
            assert min(o.size[0], o.size[2]) <= 0.1 and not o.obstacle


def test_some_rooms_are_l_shaped_and_every_class_appears():
    assert sum(len(s.floor_rects) == 2 for s in ALL) >= 5
    seen = {o.object_type for s in ALL for o in s.objects}
    assert seen == set(CLASSES)
