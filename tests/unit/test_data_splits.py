"""Splits: by scene (disjoint, 60:20:20, seeded, order-free) and by image (stable hash)."""

from __future__ import annotations

import pytest

from colman.data.splits import image_split, scene_split
from colman.errors import DataError

TRAIN20 = [f"FloorPlan{i}" for i in range(201, 221)]


def test_scene_split_20_scenes_is_12_4_4_disjoint_and_complete():
    s = scene_split(TRAIN20)
    assert [len(s[k]) for k in ("train", "val", "test")] == [12, 4, 4]
    assert sorted(s["train"] + s["val"] + s["test"]) == sorted(TRAIN20)
    assert not set(s["train"]) & set(s["val"]) and not set(s["val"]) & set(s["test"])


def test_scene_split_is_deterministic_and_order_free():
    assert scene_split(TRAIN20, seed=3) == scene_split(list(reversed(TRAIN20)), seed=3)
    assert scene_split(TRAIN20, seed=3) != scene_split(TRAIN20, seed=4)


def test_scene_split_small():
    assert [len(v) for v in scene_split(["A", "B", "C"]).values()] == [1, 1, 1]
    assert [len(v) for v in scene_split([f"S{i}" for i in range(30)]).values()] == [18, 6, 6]
    with pytest.raises(DataError, match="--split-by image"):
        scene_split(["A", "B"])


def test_image_split_is_stable_and_near_the_ratios():
    keys = [f"FloorPlan201/p{p:05d}/t{t:02d}" for p in range(1000) for t in range(12)]
    first = [image_split(k) for k in keys]
    assert first == [image_split(k) for k in keys]
    shares = {s: first.count(s) / len(keys) for s in ("train", "val", "test")}
    assert abs(shares["train"] - 0.6) < 0.02 and abs(shares["val"] - 0.2) < 0.02 and abs(shares["test"] - 0.2) < 0.02
    assert [image_split(k, seed=1) for k in keys[:200]] != first[:200]
