"""Audit: switching a dataset's split at training time keeps the dataset's split seed and leaks no scene."""

from __future__ import annotations

import json

from colman.data.reader import open_index
from colman.data.splits import SPLITS, scene_split
from colman.data.synthetic import write_synthetic_dataset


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
