"""Fixtures shared by unit-test modules (the project-wide ones are in tests/conftest.py)."""

from __future__ import annotations

import pytest

RECORDING_SCENE = "FloorPlan227"


@pytest.fixture(scope="module")
def recording_setup(tmp_path_factory):
    """(env, the first 3 fixed static episodes of FloorPlan227) with a 40 agent-step cap, for the recorder tests."""
    from colman.config import SimConfig, TaskConfig
    from colman.tasks.env import FurnLiftEnv
    from colman.tasks.episode_sets import fixed_episodes

    sim, task = SimConfig(), TaskConfig(scenes=RECORDING_SCENE, scene_type="static", max_agent_steps=40)
    env = FurnLiftEnv(sim, task, frames=False)
    eps, _ = fixed_episodes(env.task, [RECORDING_SCENE], 3, cache_dir=tmp_path_factory.mktemp("episodes"))
    yield env, eps
    env.close()
