"""Fixed evaluation episode sets: deterministic, prefix-stable, cached, reloaded, refused when they do not fit.

A stored file is replayed only under the settings that fixed its goal poses (fov, sample tries), and a damaged
entry is a one-line DataError naming the file and the entry."""

from __future__ import annotations

import json

import pytest

from colman.config import SimConfig, TaskConfig
from colman.errors import DataError
from colman.tasks import episode_sets
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import fixed_episodes, load_episodes
from colman.tasks.episodes import EpisodeSpec, read_episode_file, write_episode_file


@pytest.fixture(scope="module")
def task():
    env = FurnLiftEnv(SimConfig(size=16), TaskConfig(scenes="living-val"), frames=False)
    yield env.task
    env.close()


def test_fixed_sets_are_deterministic_prefix_stable_and_cached(task, tmp_path, monkeypatch):
    a, _ = fixed_episodes(task, ["FloorPlan224"], 4, cache_dir=tmp_path / "a")
    b, _ = fixed_episodes(task, ["FloorPlan224"], 2, cache_dir=tmp_path / "b")
    assert [e.to_dict() for e in a[:2]] == [e.to_dict() for e in b]  # same episodes anywhere; N=2 is a prefix
    assert [e.index for e in a] == [0, 1, 2, 3] and len({json.dumps(e.to_dict()) for e in a}) == 4
    calls = []
    real = episode_sets.generate
    monkeypatch.setattr(episode_sets, "generate", lambda *x, **k: calls.append(x[2]) or real(*x, **k))
    again, _ = fixed_episodes(task, ["FloorPlan224"], 4, cache_dir=tmp_path / "a")
    assert calls == [] and [e.to_dict() for e in again] == [e.to_dict() for e in a]  # reloaded, not redrawn
    more, _ = fixed_episodes(task, ["FloorPlan224"], 5, cache_dir=tmp_path / "a")
    assert [list(c) for c in calls] == [[4]] and [e.to_dict() for e in more[:4]] == [e.to_dict() for e in a]


def test_a_stale_cache_file_is_regenerated(task, tmp_path):
    eps, _ = fixed_episodes(task, ["FloorPlan225"], 2, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.json")
    data = json.loads(path.read_text())
    data["scene_digests"]["FloorPlan225"] = "an older scene"
    data["episodes"][0]["agents"][0]["x"] += 100.0
    path.write_text(json.dumps(data))
    again, _ = fixed_episodes(task, ["FloorPlan225"], 2, cache_dir=tmp_path)
    assert [e.to_dict() for e in again] == [e.to_dict() for e in eps]


def test_episode_files_round_trip_and_check_their_settings(task, tmp_path):
    eps, digests = fixed_episodes(task, ["FloorPlan221"], 2, cache_dir=tmp_path / "c")
    p = tmp_path / "set.json"
    key = episode_sets.episode_key(task.sim, task.task)
    write_episode_file(p, key, digests, eps)
    assert [e.to_dict() for e in read_episode_file(p)["episodes"]] == [e.to_dict() for e in eps]
    assert len(load_episodes(p, task.sim, task.task, per_scene=1)) == 1
    with pytest.raises(DataError, match="visibility_distance"):
        load_episodes(p, SimConfig(visibility_distance=1.5), task.task)
    with pytest.raises(DataError, match="no episodes"):
        load_episodes(p, task.sim, task.task, scenes=["FloorPlan230"])
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="not valid JSON"):
        read_episode_file(bad)
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(DataError, match="not a colman episode file"):
        read_episode_file(bad)
    with pytest.raises(DataError, match="malformed"):
        EpisodeSpec.from_dict({"scene": "FloorPlan221", "scene_type": "dynamic"})


def test_a_replayed_episode_starts_where_it_was_drawn(task, tmp_path):
    (spec,) = fixed_episodes(task, ["FloorPlan222"], 1, cache_dir=tmp_path)[0]
    task.start(spec)
    assert [task.agent_xz(i) for i in range(2)] == [(a["x"], a["z"]) for a in spec.agents]
    assert task.optimal_joint_steps == spec.extra["optimal_joint_steps"]


def test_fixed_episodes_do_not_depend_on_the_frame_size(tmp_path):
    """Embedded visibility is per pixel, so sets are drawn at one size: a 16-px and an 84-px task get the same set."""
    sets = []
    for size in (16, 84):
        env = FurnLiftEnv(SimConfig(size=size), TaskConfig(scenes="living-val"), frames=False)
        eps, _ = fixed_episodes(env.task, ["FloorPlan222", "FloorPlan223"], 3, cache_dir=tmp_path / str(size))
        sets.append([e.to_dict() for e in eps])
    assert sets[0] == sets[1]
    assert all(e.get("goals") for e in sets[0])  # goal poses are part of what must agree


def test_an_episode_file_made_at_another_fov_is_refused(task, tmp_path):
    # The stored goal poses are where the TV is visible at the file's field of view; at fov 60 the expert replaying
    # a fov-90 file headed for poses that no longer see the TV and failed every episode (500 agent-steps).
    eps, digests = fixed_episodes(task, ["FloorPlan221"], 1, cache_dir=tmp_path / "c")
    p = tmp_path / "set.json"
    write_episode_file(p, episode_sets.episode_key(task.sim, task.task), digests, eps)
    with pytest.raises(DataError, match=r"fov = 90\.0, this run has 60\.0; pass --fov 90\.0"):
        load_episodes(p, SimConfig(size=16, fov=60.0), task.task)
    assert len(load_episodes(p, SimConfig(size=16, fov=90.0), task.task)) == 1


def _entry(task, tmp_path):
    (spec,) = fixed_episodes(task, ["FloorPlan222"], 1, cache_dir=tmp_path / "e")[0]
    return spec.to_dict()


@pytest.mark.parametrize(
    "damage, what",
    [
        (lambda d: d["agents"][0].pop("y"), "'y'"),
        (lambda d: d.update(agents=d["agents"][:1]), "2 agents"),
        (lambda d: d.update(goals="x"), "goals"),
        (lambda d: d.update(goals=[[1.0, 2.0]]), "goals"),
        (lambda d: d.update(scene="FloorPlan999"), "FloorPlan999"),
    ],
)
def test_a_damaged_episode_entry_is_a_data_error_when_read(task, tmp_path, damage, what):
    # these passed the reader and failed mid-evaluation as internal errors (KeyError 'y', IndexError, ValueError),
    # after the run directory had been made
    d = _entry(task, tmp_path)
    damage(d)
    with pytest.raises(DataError, match=f"malformed.*{what}"):
        EpisodeSpec.from_dict(d)


def test_a_sound_entry_still_reads_back_equal(task, tmp_path):
    d = _entry(task, tmp_path)
    spec = EpisodeSpec.from_dict(d)
    assert spec.to_dict() == d and spec.extra["goals"] == d["goals"]


def test_a_damaged_entry_in_a_file_names_the_file_and_the_entry(task, tmp_path):
    d = _entry(task, tmp_path)
    d["agents"][1].pop("y")
    p = tmp_path / "set.json"
    write_episode_file(
        p, episode_sets.episode_key(task.sim, task.task), {}, [EpisodeSpec.from_dict(_entry(task, tmp_path))]
    )
    data = json.loads(p.read_text())
    data["episodes"].append(d)
    p.write_text(json.dumps(data))
    with pytest.raises(DataError, match=r"set\.json, entry 1: episode entry is malformed \(KeyError: 'y'\)"):
        read_episode_file(p)


def test_sample_tries_is_part_of_the_cache_key_when_not_at_its_default(tmp_path):
    # [task] sample_tries = 1 keeps other starts than the default 10 (9 of 150 val episodes differed), but both read
    # the same cache file: the fixed set was whichever setting had filled the cache first
    sim = SimConfig(size=16)
    default = episode_sets.episode_key(sim, TaskConfig())
    one = episode_sets.episode_key(sim, TaskConfig(sample_tries=1))
    assert "sample_tries" not in default and one["sample_tries"] == 1  # default cache file names are unchanged
    assert episode_sets.cache_path(tmp_path, one, "FloorPlan221") != episode_sets.cache_path(
        tmp_path, default, "FloorPlan221"
    )
