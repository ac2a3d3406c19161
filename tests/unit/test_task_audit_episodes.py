"""Audit findings on fixed episode files: settings that change the stored goal poses must match when replaying."""

from __future__ import annotations

import json

import pytest

from colman.config import SimConfig, TaskConfig
from colman.errors import DataError
from colman.tasks import episode_sets
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import fixed_episodes, load_episodes
from colman.tasks.episodes import EpisodeSpec, write_episode_file


@pytest.fixture(scope="module")
def task():
    env = FurnLiftEnv(SimConfig(size=16), TaskConfig(scenes="living-val"), frames=False)
    yield env.task
    env.close()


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
    from colman.tasks.episodes import read_episode_file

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
