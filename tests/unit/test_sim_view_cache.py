"""The process's one view cache: controllers share their renders, their budgets add up, and no pixel changes.

Each test uses a resolution no other test renders at, so the views it asks for are new to the process's cache.
"""

from __future__ import annotations

import dataclasses
import gc

import numpy as np

from colman.sim.embedded import EmbeddedController
from colman.sim.embedded.rendering.views import process_views
from colman.sim.embedded.rooms.catalogue import load_scene


class _Owner:
    pass


WALK = ("MoveAhead", "RotateRight", "MoveAhead", "LookDown", "RotateLeft", "MoveAhead", "LookUp")


def _frames(c: EmbeddedController) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Both agents' frame, depth and ids after each step of WALK (agent 0 acts)."""
    out = []
    for action in WALK:
        ev = c.step(action=action, agentId=0)
        out += [(e.frame, e.depth_frame, e.instance_segmentation_frame) for e in ev.events]
    return out


def test_a_second_controller_reuses_the_first_ones_renders_with_the_same_pixels():
    size = {"width": 44, "height": 40}
    a = EmbeddedController(scene="FloorPlan203", seed=5, **size)
    first = _frames(a)
    misses = a.cache.misses
    b = EmbeddedController(scene="FloorPlan203", seed=5, **size)
    assert b.cache is a.cache
    second = _frames(b)
    assert b.cache.misses == misses  # every static view b asked for, a had rendered
    plain = _frames(EmbeddedController(scene="FloorPlan203", seed=5, cacheMB=0, **size))  # nothing cached
    for x, y, z in zip(first, second, plain, strict=True):
        for u, v, w in zip(x, y, z, strict=True):
            assert np.array_equal(u, v) and np.array_equal(u, w)


def test_rooms_of_one_name_with_other_colours_do_not_share_views():
    size = {"width": 36, "height": 36}
    room = load_scene("FloorPlan204")
    repainted = dataclasses.replace(room, style={**room.style, "wallColour": (0.9, 0.1, 0.1)})
    retinted = dataclasses.replace(room, objects=tuple(dataclasses.replace(o, tint=1.0) for o in room.objects))
    for other in (repainted, retinted):
        EmbeddedController(scene=room, seed=2, **size).step(action="Pass")  # the original's views in the cache
        c = EmbeddedController(scene=other, seed=2, **size)
        got = c.step(action="Pass").events[0].frame
        want = EmbeddedController(scene=other, seed=2, cacheMB=0, **size).step(action="Pass").events[0].frame
        assert np.array_equal(got, want)
        assert not np.array_equal(got, EmbeddedController(scene=room, seed=2, **size).last_event.events[0].frame)


def test_the_budget_is_the_sum_of_the_controllers_shares_and_shrinks_when_they_go():
    gc.collect()
    cache, give_back = process_views(1, _Owner())  # the process's cache, as it is now
    give_back()
    before = cache.max_bytes
    a = EmbeddedController(scene="FloorPlan205", seed=0, width=32, height=30, cacheMB=3)
    b = EmbeddedController(scene="FloorPlan205", seed=0, width=32, height=30, cacheMB=5)
    assert a.cache is b.cache is cache
    assert cache.max_bytes == before + 8 * 2**20
    assert a.table.layer_budget == 3 * 2**20 // 4  # a controller's episode layers: a quarter of its own share
    b.stop()
    assert cache.max_bytes == before + 3 * 2**20
    b.stop()  # given back once only
    assert cache.max_bytes == before + 3 * 2**20
    assert b.step(action="MoveAhead").events[0].frame.shape == (30, 32, 3)  # a stopped controller still renders
    del a
    gc.collect()
    assert cache.max_bytes == before
    assert cache.bytes <= cache.max_bytes


def test_a_shrinking_budget_drops_the_oldest_views():
    gc.collect()
    a = EmbeddedController(scene="FloorPlan206", seed=0, width=30, height=28, cacheMB=1)
    _frames(a)
    cache = a.cache
    b = EmbeddedController(scene="FloorPlan206", seed=0, width=30, height=28, cacheMB=1)
    held = cache.bytes
    assert held > 0
    budget = cache.max_bytes
    cache.resize(-(budget - held // 2))
    assert 0 < cache.bytes <= held // 2
    cache.resize(budget - held // 2)
    assert cache.max_bytes == budget
    del a, b
