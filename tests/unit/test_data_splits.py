"""Splits: by scene (disjoint, 60:20:20, seeded, order-free) and by image (stable hash); a split switched when the
dataset is read keeps the dataset's split seed."""

from __future__ import annotations

import json

import pytest

from colman.data.reader import open_index
from colman.data.splits import SPLITS, image_split, scene_split
from colman.data.synthetic import write_synthetic_dataset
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


def test_split_by_scene_override_uses_the_datasets_split_seed(tmp_path):
    data = write_synthetic_dataset(tmp_path / "d", scenes=5, frames_per_scene=4, frames_per_shard=4, split_by="image")
    m = json.loads((data / "manifest.json").read_text())
    m["split"]["seed"] = 3  # as colman collect --split-by image --split-seed 3 records it
    (data / "manifest.json").write_text(json.dumps(m))
    idx = open_index(data, verify=False, split_by="scene")
    expected = scene_split(m["plan"]["scenes"], 3)
    assert expected != scene_split(m["plan"]["scenes"], 0)  # the seed matters for these 5 scenes
    for i, s in enumerate(SPLITS):
        scenes = {idx.scenes[k] for k in idx.scene[idx.split == i]}
        assert scenes == set(expected[s])  # whole scenes, the dataset's seed: no scene in two splits
