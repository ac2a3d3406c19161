"""The episode recorder as the evaluator's observer: it never changes an episode, records the episodes it is
asked for with one frame per joint step (plus the start), and keeps only failures with ``failures=True``."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from colman.evaluation.agents import make_agent
from colman.evaluation.evaluator import run_episode
from colman.evaluation.recording import EpisodeRecorder, RecordConfig, episode_key, make_recorder, room_map

SCENE = "FloorPlan227"


@pytest.fixture(scope="module")
def setup(recording_setup):
    return recording_setup  # tests/unit/conftest.py


class Spy:
    """Wraps an agent and writes down every joint action it takes."""

    def __init__(self, agent):
        self.agent, self.needs_frames, self.actions = agent, agent.needs_frames, []

    def reset(self, env, spec):
        self.agent.reset(env, spec)

    def act(self, obs, infos):
        a = self.agent.act(obs, infos)
        self.actions.append(dict(a))
        return a


@pytest.mark.parametrize("agent_name", ["expert", "random"])
def test_recording_does_not_change_the_episode(setup, tmp_path, agent_name):
    env, eps = setup
    rec = make_recorder(RecordConfig(episodes=2, size=64), eps, tmp_path)
    for spec in eps[:2]:
        plain, recorded = Spy(make_agent(agent_name, {})), Spy(make_agent(agent_name, {}))
        a = run_episode(env, plain, spec)
        b = run_episode(env, recorded, spec, rec)
        assert a == b and plain.actions == recorded.actions
        path = tmp_path / f"{episode_key(spec.scene, spec.scene_type, spec.index)}.gif"
        with Image.open(path) as im:
            assert im.n_frames == b["ep_length"] // 2 + 1  # the start, then one frame per joint step
    assert len(rec.written) == 2


def test_only_the_selected_episodes_are_recorded(setup, tmp_path):
    env, eps = setup
    rec = make_recorder(RecordConfig(episodes=1, size=64), eps, tmp_path)
    records = [run_episode(env, make_agent("expert", {}), s, rec) for s in eps]
    entries = rec.finish(records)
    assert [p.name for p in tmp_path.glob("*.gif")] == [f"{SCENE}-static-000.gif"]
    assert [e["file"] for e in entries] == [f"{SCENE}-static-000.gif"] and entries[0]["success"] == 1.0
    index = json.loads((tmp_path / "index.json").read_text())
    assert index["format"] == "gif" and index["recordings"] == entries


def test_failures_mode_keeps_the_first_n_failures_only(setup, tmp_path):
    env, eps = setup
    rec = EpisodeRecorder(RecordConfig(episodes=5, failures=True, size=64), tmp_path / "e", None, "gif")
    expert = [run_episode(env, make_agent("expert", {}), s, rec) for s in eps]
    lifted = {episode_key(r["scene"], r["scene_type"], r["index"]) for r in expert if r["success"] == 1.0}
    assert lifted and not any((tmp_path / "e" / f"{k}.gif").exists() for k in lifted)  # successes are not kept
    rec = EpisodeRecorder(RecordConfig(episodes=5, failures=True, size=64), tmp_path, None, "gif")
    random = [run_episode(env, make_agent("random", {}), s, rec) for s in eps]
    failed = [r for r in random if r["success"] < 1.0]
    assert failed and len(list(tmp_path.glob("*.gif"))) == len(failed)
    # as after parallel workers that each recorded their failures: finish keeps the first N in episode order
    trim = EpisodeRecorder(RecordConfig(episodes=1, failures=True, size=64), tmp_path, None, "gif")
    entries = trim.finish(random)
    first = episode_key(failed[0]["scene"], failed[0]["scene_type"], failed[0]["index"])
    assert [e["file"] for e in entries] == [f"{first}.gif"] and len(list(tmp_path.glob("*.gif"))) == 1
    with Image.open(tmp_path / f"{first}.gif") as im:
        assert im.n_frames == 40 // 2 + 1  # cut at 40 agent-steps


def test_room_map_of_an_episode_has_its_tv_and_cells(setup):
    env, eps = setup
    env.reset(options={"episode": eps[0]})
    room = room_map(env)
    assert room.source == "scene" and room.tv_id == env.task.tv_id and room.tv is not None
    assert len(room.cells) == len(env.task.graph.cells)
    x, z = env.task.agent_xz(0)
    assert min(abs(cx - x) + abs(cz - z) for cx, cz in room.cells) < 1e-6  # agents stand on the map's cells
