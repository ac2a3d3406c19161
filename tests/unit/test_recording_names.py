"""Recordings of episodes that share a (scene, scene type, index) key: an --episodes-file whose episodes have no
index (-1) or repeat one. Each episode keeps its own file; none is silently overwritten by the next."""

from __future__ import annotations

import dataclasses
import json

import pytest
from PIL import Image

from colman.evaluation.agents import make_agent
from colman.evaluation.evaluator import run_episode
from colman.evaluation.recording import RecordConfig, episode_stems, make_recorder

SCENE = "FloorPlan227"


@pytest.fixture(scope="module")
def setup(recording_setup):
    return recording_setup  # tests/unit/conftest.py


def test_unique_keys_keep_their_names_and_clashing_ones_get_their_list_position(setup):
    _, eps = setup
    assert episode_stems(eps) == [f"{SCENE}-static-000", f"{SCENE}-static-001", f"{SCENE}-static-002"]
    clash = [dataclasses.replace(e, index=-1) for e in eps[:2]] + [eps[2]]
    assert episode_stems(clash) == [f"{SCENE}-static-ep0000", f"{SCENE}-static-ep0001", f"{SCENE}-static-002"]


@pytest.mark.parametrize("index", [-1, 0])
def test_episodes_sharing_a_key_each_get_their_own_recording(setup, tmp_path, index):
    env, eps = setup
    clash = [dataclasses.replace(e, index=index) for e in eps]
    rec = make_recorder(RecordConfig(episodes=3, size=64), clash, tmp_path)
    records = [run_episode(env, make_agent("expert", {}), s, rec) for s in clash]
    entries = rec.finish(records)
    files = sorted(p.name for p in tmp_path.glob("*.gif"))
    assert len(files) == 3 and sorted(e["file"] for e in entries) == files
    for e, r in zip(entries, records, strict=True):  # each file is its own episode's (frame count = its length)
        assert e["ep_length"] == r["ep_length"]
        with Image.open(tmp_path / e["file"]) as im:
            assert im.n_frames == r["ep_length"] // 2 + 1
    index = json.loads((tmp_path / "index.json").read_text())
    assert [e["file"] for e in index["recordings"]] == [e["file"] for e in entries]


def test_index_lists_each_recording_as_it_is_written_so_an_interrupt_keeps_it(setup, tmp_path):
    env, eps = setup
    rec = make_recorder(RecordConfig(episodes=2, size=64), eps, tmp_path)
    first = run_episode(env, make_agent("expert", {}), eps[0], rec)  # then the evaluation is interrupted
    index = json.loads((tmp_path / "index.json").read_text())
    assert [e["file"] for e in index["recordings"]] == [f"{SCENE}-static-000.gif"]
    assert index["recordings"][0]["ep_length"] == first["ep_length"]
