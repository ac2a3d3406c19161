"""Embedded metadata: ``objects`` is made only when used, looks complete to every reader, and is shared safely."""

from __future__ import annotations

import copy
import gc
import json
import pickle
import weakref

import pytest

from colman.sim.embedded import EmbeddedController

SCENE = "FloorPlan207"


@pytest.fixture()
def ctrl() -> EmbeddedController:
    return EmbeddedController(scene=SCENE, seed=0, width=40, height=40)


def _reference(scene: str = SCENE) -> list[dict]:
    c = EmbeddedController(scene=scene, seed=0, width=40, height=40)
    c.step(action="RotateLeft")
    return copy.deepcopy(c.step(action="Pass").metadata["objects"])


def test_reading_the_success_flag_renders_nothing(ctrl):
    ev = ctrl.step(action="RotateLeft")
    md = ev.metadata
    assert md["lastActionSuccess"] is True and md["agent"]["rotation"]["y"] in (0.0, 90.0, 180.0, 270.0)
    assert md.get("lastActionSuccess") is True and md.get("nothing", 3) == 3 and "objects" in md
    assert not ev.events[0]._snap.views  # no view was drawn for these reads
    objects = md["objects"]
    assert 0 in ev.events[0]._snap.views and len(objects) > 20
    assert md["objects"] is objects  # made once


@pytest.mark.parametrize(
    "read",
    [
        lambda md: json.loads(json.dumps(md))["objects"],
        lambda md: dict(md)["objects"],
        lambda md: {**md}["objects"],
        lambda md: pickle.loads(pickle.dumps(md))["objects"],
        lambda md: copy.deepcopy(md)["objects"],
        lambda md: copy.copy(md)["objects"],
        lambda md: md.copy()["objects"],
        lambda md: ({} | md)["objects"],
        lambda md: (md | {})["objects"],
        lambda md: md.get("objects"),
        lambda md: dict(md.items())["objects"],
        lambda md: list(md.values())[list(md).index("objects")],
        lambda md: (lambda **kw: kw["objects"])(**md),
    ],
    ids=[
        "json",
        "dict",
        "unpack",
        "pickle",
        "deepcopy",
        "copy",
        "dict.copy",
        "ror",
        "or",
        "get",
        "items",
        "values",
        "kwargs",
    ],  # fmt: skip
)
def test_every_way_of_reading_metadata_sees_the_objects(ctrl, read):
    ctrl.step(action="RotateLeft")
    md = ctrl.step(action="Pass").metadata
    got = read(md)
    assert [o["objectId"] for o in got] == [o["objectId"] for o in _reference()]
    assert [o["visible"] for o in got] == [o["visible"] for o in _reference()]


def test_membership_length_and_equality_count_the_objects(ctrl):
    md = ctrl.step(action="Pass").metadata
    assert "objects" in md
    md2 = ctrl.step(action="Pass").metadata
    assert len(md2) == len(dict(md2)) and "objects" in list(md2.keys())
    md3 = ctrl.step(action="Pass").metadata
    plain = dict(md3)
    assert md3 == plain and plain == md3 and not (md3 != plain)
    assert type(pickle.loads(pickle.dumps(md3))) is dict  # pickles as the plain dict it stands for


def test_setting_objects_replaces_the_lazy_list(ctrl):
    md = ctrl.step(action="Pass").metadata
    md["objects"] = []
    assert md["objects"] == [] and ctrl.last_event.events[0]._view is None


def _new_episode(c: EmbeddedController, seed: int) -> None:
    c.step(action="DisableAllObjectsOfType", objectType="Television")
    assert c.step(action="CreateObjectOnFloor", objectType="Television", seed=seed).metadata["lastActionSuccess"]


def _comparable(objects: list[dict]) -> list[dict]:
    """Entries without the TV's id and name (a TV placed where an earlier one stood gets a ``|2`` suffix)."""
    return [{k: v for k, v in o.items() if o["objectType"] != "Television" or k not in ("objectId", "name")}
            for o in objects]  # fmt: skip


def test_entries_do_not_depend_on_the_episodes_before(ctrl):
    """Static objects' entries are shared across episodes; an event reads the same as in a fresh controller."""
    for seed in range(3):  # episodes with the TV placed elsewhere each time, each visiting a few positions
        _new_episode(ctrl, seed)
        for a in ("MoveAhead", "RotateLeft", "MoveAhead", "RotateRight", "MoveAhead"):
            ctrl.step(action=a).metadata["objects"]
    shared = ctrl.table.static_entries
    poses = [(p.x, p.z, p.rotation) for p in ctrl.poses]
    _new_episode(ctrl, 7)
    assert ctrl.table.static_entries is shared and len(shared.by_pos) >= 3  # the new episode reuses them
    got = [ctrl.step(action=a).metadata["objects"] for a in ("RotateLeft", "MoveAhead", "RotateLeft")]

    fresh = EmbeddedController(scene=SCENE, seed=0, width=40, height=40)
    for agent, (x, z, yaw) in enumerate(poses):  # the same poses as when the TV was placed: the same TV spot
        fresh.step(action="TeleportFull", position={"x": x, "y": 0.9, "z": z}, rotation=yaw, horizon=0, agentId=agent)
    _new_episode(fresh, 7)
    want = [fresh.step(action=a).metadata["objects"] for a in ("RotateLeft", "MoveAhead", "RotateLeft")]
    assert [_comparable(g) for g in got] == [_comparable(w) for w in want]
    assert any(o["visible"] for g in got for o in g)


def test_events_go_when_dropped_without_the_garbage_collector(ctrl):
    """No reference cycles: an event (and the views it holds) is freed as soon as nobody refers to it."""
    gc.collect()
    gc.disable()
    try:
        ev = ctrl.step(action="RotateLeft")
        _ = ev.events[1].frame, ev.events[1].instance_masks, ev.events[1].metadata["objects"]
        md = ev.events[0].metadata  # kept, with its objects still unmade
        refs = [weakref.ref(e) for e in ev.events]
        assert ev.events[0].events[0] is ev.events[0]
        del ev
        ctrl.step(action="RotateRight")  # the controller lets go of its last event
        assert [r() for r in refs] == [None, None]
        objects = md["objects"]  # made after its event went, from the world as it was at that step
    finally:
        gc.enable()
    ctrl.step(action="RotateLeft")
    assert objects == ctrl.step(action="Pass").events[0].metadata["objects"]


@pytest.mark.parametrize(("scene", "vd"), [(SCENE, 1.25), ("FloorPlan201", 1.25), ("FloorPlan202", 2.0)])
def test_object_visible_says_what_the_objects_list_says(scene, vd):
    """``Event.object_visible`` (no objects list) against the list's ``visible``, for every object, on many poses."""
    import numpy as np

    c = EmbeddedController(scene=scene, seed=1, width=48, height=48, visibilityDistance=vd)
    _new_episode(c, 3)
    rng = np.random.default_rng(0)
    moves = ["MoveAhead", "MoveAhead", "MoveBack", "MoveLeft", "MoveRight", "RotateLeft", "RotateRight", "LookDown",
             "LookUp", "Pass"]  # fmt: skip
    cells = c.reachable_positions()
    checked = seen = beyond = 0
    for step in range(160):
        if step % 20 == 0:  # jump somewhere else now and then: more of the room in view
            p = cells[int(rng.integers(len(cells)))]
            c.step(action="TeleportFull", position=p, rotation=float(rng.integers(4)) * 90.0, horizon=0.0,
                   agentId=int(rng.integers(2)))  # fmt: skip
        ev = c.step(action=moves[int(rng.integers(len(moves)))], agentId=int(rng.integers(2)))
        for e in ev.events:
            ids = [o.object_id for o in e._snap.table.objects]
            fast = [e.object_visible(oid) for oid in ids]  # asked first: the list is not made yet
            assert [e.object_visible(oid) for oid in ids for _ in "ab"] == [v for v in fast for _ in "ab"]  # memo
            assert not dict.__contains__(e.metadata, "objects")
            listed = {o["objectId"]: o for o in e.metadata["objects"]}
            assert fast == [listed[oid]["visible"] for oid in ids] and {type(v) for v in fast} == {bool}
            assert [e.object_visible(oid) for oid in ids] == fast  # and read from the list, once made
            checked += len(ids)
            seen += sum(fast)
            beyond += sum(1 for oid in ids if oid in e.instance_counts and listed[oid]["distance"] > vd)
        assert not ev.events[0].object_visible("Nothing|1|2|3")
    assert checked > 5000 and seen > 200 and beyond > 200  # both halves of the rule decided many answers


def test_object_visible_follows_a_replaced_objects_list(ctrl):
    ev = ctrl.step(action="RotateLeft").events[0]
    ids = [o.object_id for o in ev._snap.table.objects]
    shown = next(oid for oid in ids if ev.object_visible(oid))
    hidden = next(oid for oid in ids if not ev.object_visible(oid))
    ev.metadata["objects"] = [{"objectId": hidden, "visible": True}]
    assert ev.object_visible(hidden) and not ev.object_visible(shown)


def test_object_visible_at_exactly_the_visibility_distance():
    """``distance == visibilityDistance`` is visible, in the list and in ``object_visible`` alike."""
    e = EmbeddedController(scene=SCENE, seed=0, width=48, height=48).step(action="Pass").events[0]
    d, oid = max((o["distance"], o["objectId"]) for o in e.metadata["objects"] if o["objectId"] in e.instance_counts)
    assert d > 0
    at = EmbeddedController(scene=SCENE, seed=0, width=48, height=48, visibilityDistance=d)  # the same poses
    e = at.step(action="Pass").events[0]
    assert e.object_visible(oid) is True and e.metadata["objects"][e._snap.table.index(oid)]["visible"] is True
