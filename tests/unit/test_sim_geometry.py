"""Pure geometry of the embedded rooms, checked against hand-worked values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colman.sim.embedded.geometry import (
    components,
    free_cells,
    local_to_world,
    outline_segments,
    point_rect_distance,
    point_segment_distance,
    yaw_vectors,
)
from colman.sim.embedded.rng import StableRandom, seed_from


@pytest.mark.parametrize(
    ("yaw", "fwd", "right"),
    [(0, (0, 1), (1, 0)), (90, (1, 0), (0, -1)), (180, (0, -1), (-1, 0)), (270, (-1, 0), (0, 1))],
)
def test_yaw_vectors_are_exact_at_right_angles(yaw, fwd, right):
    f, r = yaw_vectors(yaw)
    assert f == pytest.approx(fwd, abs=0) and r == pytest.approx(right, abs=0)


def test_yaw_vectors_at_30_degrees():
    (fx, fz), _ = yaw_vectors(30)
    assert (fx, fz) == pytest.approx((0.5, math.sqrt(3) / 2))


def test_local_to_world_turns_the_front_to_the_yaw():
    # a 2 m wide, 1 m deep box whose front (+z local) faces +x after a 90 degree turn, centred at (3, 4)
    box = local_to_world((-1.0, 0.0, -0.5, 1.0, 0.8, 0.5), 3.0, 4.0, 90.0)
    assert box == pytest.approx((2.5, 0.0, 3.0, 3.5, 0.8, 5.0))
    lifted = local_to_world((-0.1, 0.0, -0.1, 0.1, 0.2, 0.1), 0.0, 0.0, 0.0, base_y=0.5)
    assert lifted[1] == pytest.approx(0.5) and lifted[4] == pytest.approx(0.7)


def test_point_rect_distance_hand_values():
    rects = np.array([[0.0, 0.0, 1.0, 1.0]])
    d = point_rect_distance(np.array([0.5, 2.0, 4.0]), np.array([0.5, 0.5, 5.0]), rects)[:, 0]
    assert d == pytest.approx([0.0, 1.0, 5.0])  # inside; 1 m right; corner (1,1)->(4,5) = 3-4-5


def test_point_segment_distance_hand_values():
    segs = np.array([[0.0, 0.0, 2.0, 0.0]])
    d = point_segment_distance(np.array([1.0, 3.0]), np.array([0.5, 4.0]), segs)[:, 0]
    assert d == pytest.approx([0.5, math.hypot(1.0, 4.0)])


def test_free_cells_keep_clear_of_walls_and_boxes():
    floor = np.array([[0.0, 0.0, 2.0, 2.0]])
    walls = outline_segments([(0, 0), (2, 0), (2, 2), (0, 2)])
    cells = free_cells(floor, walls, np.zeros((0, 4)), 0.25, radius=0.2)
    assert min(cells) == (1, 1) and max(cells) == (7, 7) and len(cells) == 49  # 0.25..1.75 on both axes
    blocked = free_cells(floor, walls, np.array([[0.9, 0.9, 1.1, 1.1]]), 0.25, radius=0.2)
    # cells within 0.2 m of the box are gone: (4,4) is inside it; (3,4) is 0.15 m away; (2,4) is 0.4 m away
    assert (4, 4) not in blocked and (3, 4) not in blocked and (2, 4) in blocked


def test_components_split_and_order():
    cells = {(0, 0), (0, 1), (1, 1), (5, 5)}
    comps = components(cells)
    assert [len(c) for c in comps] == [3, 1] and comps[0] == {(0, 0), (0, 1), (1, 1)}


def test_stable_random_is_seeded_from_the_string():
    a, b = StableRandom("FloorPlan201"), StableRandom("FloorPlan201")
    assert [a.random() for _ in range(5)] == [b.random() for _ in range(5)]
    assert seed_from("FloorPlan201") == int.from_bytes(
        __import__("hashlib").sha256(b"FloorPlan201").digest()[:8], "big"
    )
    r = StableRandom(3)
    assert all(2 <= r.randint(2, 4) <= 4 for _ in range(200))
    assert sorted(r.shuffled(list(range(10)))) == list(range(10))
    assert r.snapped(4.0, 8.0, 0.25) % 0.25 == pytest.approx(0.0)
