"""Audit findings on fixed episode files: settings that change the stored goal poses must match when replaying."""

from __future__ import annotations

import pytest

from colman.config import SimConfig, TaskConfig
from colman.errors import DataError
from colman.tasks import episode_sets
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import fixed_episodes, load_episodes
from colman.tasks.episodes import write_episode_file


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
