"""Top-down maps: the world -> pixel transform against hand values, the free-space outline of a few cells, and
drawing on the embedded simulator (agents, furniture, the TV and the door at the pixels their positions give)."""

from __future__ import annotations

import numpy as np
import pytest

from colman.evaluation import topdown as td
from colman.sim.embedded.rooms.catalogue import load_scene
from colman.sim.rooms import room_geometry


def pixel(img, t, x, z):
    u, v = t.to_pixel(x, z)
    return img.getpixel((int(u), int(v)))


def test_transform_hand_values():
    t = td.MapTransform.fit((0.0, 0.0, 4.0, 2.0), 106, margin=3)
    assert t.scale == 50.0 and t.width == 206 and t.height == 106  # (106 - 2*3) / 2 m; 4 m * 50 + 2*3
    assert t.to_pixel(0.0, 2.0) == (3.0, 3.0)  # top-left corner: smallest x, largest z
    assert t.to_pixel(4.0, 0.0) == (203.0, 103.0)
    assert t.to_pixel(1.0, 1.5) == (53.0, 28.0)
    assert t.rect((1.0, 0.5, 2.0, 1.5)) == (53.0, 28.0, 103.0, 78.0)  # PIL (left, top, right, bottom)
    narrow = td.MapTransform.fit((0.0, 0.0, 4.0, 2.0), 106, max_width=106, margin=3)
    assert narrow.scale == 25.0 and narrow.width == 106  # the width binds: (106 - 6) / 4 m


def test_heading_0_is_up_and_90_is_right():
    assert td.heading(0.0) == pytest.approx((0.0, -1.0))
    assert td.heading(90.0) == pytest.approx((1.0, 0.0))
    assert td.heading(180.0) == pytest.approx((0.0, 1.0))
    assert td.heading(270.0) == pytest.approx((-1.0, 0.0))


def test_cell_outline_of_a_domino_and_an_l():
    domino = td.cell_outline(np.array([[0.0, 0.0], [0.25, 0.0]]), 0.25)
    assert len(domino) == 6  # 2 squares share one edge: 8 - 2
    assert {tuple(s) for s in domino} >= {(0.375, -0.125, 0.375, 0.125), (-0.125, -0.125, -0.125, 0.125)}
    ell = td.cell_outline(np.array([[0.0, 0.0], [0.25, 0.0], [0.0, 0.25]]), 0.25)
    assert len(ell) == 8  # 12 - 2 shared edges * 2
    total = sum(abs(s[2] - s[0]) + abs(s[3] - s[1]) for s in ell)
    assert total == pytest.approx(8 * 0.25)


@pytest.fixture(scope="module")
def embedded_room():
    from colman.sim.embedded import EmbeddedController

    c = EmbeddedController(scene="FloorPlan226", agentCount=2, width=32, height=32)
    objects = list(c.last_event.metadata["objects"])
    reach = c.step(action="GetReachablePositions").metadata["actionReturn"]
    yield c, objects, reach
    c.stop()


def test_metadata_map_draws_furniture_tv_and_cells_where_their_boxes_are(embedded_room):
    _, objects, reach = embedded_room
    room = td.map_from_metadata(objects, reach, 0.25)
    assert room.source == "metadata" and len(room.cells) == len(reach) and len(room.walls) > 4
    assert room.tv is not None and room.tv.object_type == "Television"
    t = td.MapTransform.fit(room.bounds, 300)
    img = room_img = td.draw_room(room, t)
    td.draw_tv(img, room, t)
    sofa = next(o for o in objects if o["objectType"] == "Sofa")
    c = sofa["axisAlignedBoundingBox"]["center"]
    assert pixel(room_img, t, c["x"], c["z"]) == td.class_colour("Sofa")
    tv = room.tv.rect
    assert pixel(img, t, (tv[0] + tv[2]) / 2, (tv[1] + tv[3]) / 2) == td.TV_FILL
    boxes = [o.rect for o in room.objects if o.on_floor and o.object_type not in td.WALL_DECOR]
    free = [p for p in reach if not any(b[0] - 0.15 < p["x"] < b[2] + 0.15 and b[1] - 0.15 < p["z"] < b[3] + 0.15
                                        for b in boxes)]  # fmt: skip
    assert free and all(pixel(img, t, p["x"], p["z"]) == td.CELL for p in free)
    # outside every reachable cell and every object: not floor colour on a metadata map
    assert img.getpixel((1, 1)) == td.OUTSIDE


def test_scene_map_draws_the_walls_and_the_door(embedded_room):
    _, objects, reach = embedded_room
    scene = load_scene("FloorPlan226")
    room = td.map_from_scene(room_geometry("embedded", "FloorPlan226"), objects, reach)
    assert room.source == "scene" and len(room.walls) == len(scene.outline) and room.doors
    t = td.MapTransform.fit(room.bounds, 300)
    img = td.draw_room(room, t)
    d = room.doors[0]
    assert pixel(img, t, (d[0] + d[2]) / 2, (d[1] + d[3]) / 2) == td.DOOR
    xa, za, xb, zb = room.walls[0]
    assert pixel(img, t, (xa + xb) / 2, (za + zb) / 2) == td.WALL


def test_agents_are_drawn_at_their_true_grid_positions(embedded_room):
    c, objects, reach = embedded_room
    room = td.map_from_scene(room_geometry("embedded", "FloorPlan226"), objects, reach)
    t = td.MapTransform.fit(room.bounds, 256)
    background = td.draw_room(room, t)
    # put the agents on two reachable cells far apart, facing different ways, through the simulator
    targets = [reach[0], reach[-1]]
    for i, (p, rot) in enumerate(zip(targets, (90.0, 180.0), strict=True)):
        ev = c.step(action="TeleportFull", agentId=i, position=dict(p), rotation={"y": rot}, horizon=0.0,
                    standing=True)  # fmt: skip
        assert ev.metadata["lastActionSuccess"]
    poses = []
    for i in range(2):
        a = c.last_event.events[i].metadata["agent"]
        poses.append((a["position"]["x"], a["position"]["z"], a["rotation"]["y"]))
    assert [(p[0], p[1]) for p in poses] == [(q["x"], q["z"]) for q in targets]
    img = td.draw_state(background, room, t, poses)
    r = td.agent_radius(t, room.grid)
    for i, (x, z, rot) in enumerate(poses):
        u, v = t.to_pixel(x, z)
        assert img.getpixel((int(u), int(v))) == td.agent_colour(i)
        du, dv = td.heading(rot)  # the arrowhead on the side the agent faces is dark
        assert img.getpixel((int(u + du * r * 1.3), int(v + dv * r * 1.3))) == td.HEADING
        assert img.getpixel((int(u - du * r * 2.5), int(v - dv * r * 2.5))) != td.agent_colour(i)
    assert td.agent_colour(0) != td.agent_colour(1)
