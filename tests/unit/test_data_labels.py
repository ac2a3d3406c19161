"""Per-frame labels from an event (hand-counted pixels), and the per-scene collection plan."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from colman.classes import CLASS_INDEX
from colman.data.labels import frame_labels, soft_target
from colman.data.plan import plan_scene


@dataclass
class Ev:  # the event fields frame_labels reads (the backend protocol's names)
    frame: np.ndarray
    metadata: dict
    instance_masks: dict
    instance_detections2D: dict = field(default_factory=dict)


def _obj(oid: str, typ: str, visible: bool, distance: float) -> dict:
    return {
        "objectId": oid,
        "objectType": typ,
        "visible": visible,
        "distance": distance,
        "position": {"x": 0, "y": 0, "z": 0},
    }


def test_frame_labels_hand_counted():
    h = w = 10
    sofa = np.zeros((h, w), bool)
    sofa[5:, :] = True  # 50 pixels
    tv = np.zeros((h, w), bool)
    tv[0:2, 2:7] = True  # 10 pixels
    wall = np.zeros((h, w), bool)
    wall[2:5, :] = True  # 30 pixels, not a scene object
    pen = np.zeros((h, w), bool)  # in the masks but no pixel: left out
    ev = Ev(
        frame=np.zeros((h, w, 3), np.uint8),
        metadata={"objects": [_obj("Sofa|1", "Sofa", True, 1.0), _obj("Television|1", "Television", False, 3.0),
                              _obj("Pen|1", "Pen", False, 2.0), _obj("Vase|1", "Vase", True, 0.5)]},
        instance_masks={"Sofa|1": sofa, "Television|1": tv, "Wall|a": wall, "Pen|1": pen},
        instance_detections2D={"Sofa|1": (0, 5, 9, 9)},
    )  # fmt: skip
    lab = frame_labels(ev)
    by = {o["id"]: o for o in lab["in_view"]}
    assert set(by) == {"Sofa|1", "Television|1"}
    assert by["Sofa|1"]["pixels"] == 50 and by["Sofa|1"]["fraction"] == 0.5 and by["Sofa|1"]["box"] == [0, 5, 9, 9]
    assert by["Television|1"]["box"] == [2, 0, 6, 1]  # from the mask when the backend gives no box
    assert by["Television|1"]["visible"] is False and by["Television|1"]["distance"] == 3.0
    # the soft target: 50 sofa pixels and 10 TV pixels -> 5/6 and 1/6 (the wall is no class)
    assert lab["target"] == [[CLASS_INDEX["Television"], round(1 / 6, 6)], [CLASS_INDEX["Sofa"], round(5 / 6, 6)]]
    assert lab["visible"] == ["Sofa|1", "Vase|1"]  # the metadata's flag, pixels or not


def test_soft_target_empty_and_normalised():
    assert soft_target({}) == []
    assert soft_target({3: 1, 1: 3}) == [[1, 0.75], [3, 0.25]]


def _reach(n: int) -> list[dict]:
    return [{"x": 0.25 * (i % 7), "y": 0.9, "z": 0.25 * (i // 7)} for i in range(n)]


def test_plan_is_deterministic_and_covers_positions_once():
    a = plan_scene("FloorPlan201", _reach(40), seed=1, positions=25, shard_positions=8)
    b = plan_scene("FloorPlan201", list(reversed(_reach(40))), seed=1, positions=25, shard_positions=8)
    assert a == b
    assert [len(s.positions) for s in a] == [8, 8, 8, 1]
    numbers = [p for s in a for p, _ in s.positions]
    assert numbers == list(range(25))
    cells = [c for s in a for _, c in s.positions]
    assert len(set(cells)) == 25
    for s in a:  # the static agent never stands where the moving agent goes in its shard
        assert not {c for c, _ in s.static_candidates} & {c for _, c in s.positions}
    assert plan_scene("FloorPlan201", _reach(40), seed=2, positions=25, shard_positions=8) != a


def test_plan_all_positions_leaves_one_for_the_static_agent():
    plans = plan_scene("FloorPlan201", _reach(10), seed=0, positions=0, shard_positions=4)
    assert sum(len(s.positions) for s in plans) == 9
