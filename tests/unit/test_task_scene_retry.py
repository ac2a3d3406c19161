"""A scene without a valid episode: 10 tries there, then a new scene (Cordial Sync's FurnLift sampler).

The reference (``FurnLiftEpisodeSamplers.__call__``) runs ``for _ in range(10)`` set-up tries in the scene it drew,
then warns "Trying a new scene." and draws a new random scene. colman did 20 TV placements in the same scene and
raised a DataError.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pytest

from colman.config import SimConfig, TaskConfig
from colman.errors import DataError
from colman.sim import make_backend
from colman.tasks.env import FAILED_DRAWS_PER_SCENE, FurnLiftEnv
from colman.tasks.furnlift import SCENE_TRIES, EpisodeDrawError, FurnLiftTask

BAD, GOOD = "FloorPlan221", "FloorPlan226"


class NoGoalsIn:
    """The embedded controller, except that the TV is visible from nowhere in the scenes ``bad``."""

    def __init__(self, inner: Any, bad: set[str]) -> None:
        self.inner, self.bad, self.scene, self.resets = inner, bad, None, []

    def reset(self, scene: str, *args: Any, **kwargs: Any) -> Any:
        self.scene = scene
        self.resets.append(scene)
        return self.inner.reset(scene, *args, **kwargs)

    def step(self, action: Any = None, **kwargs: Any) -> Any:
        ev = self.inner.step(action=action, **kwargs)
        if action == "GetPositionsObjectVisibleFrom" and self.scene in self.bad:
            ev.metadata["actionReturn"] = []
        return ev

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _env(bad: set[str], scenes: str, seed: int) -> tuple[FurnLiftEnv, NoGoalsIn]:
    sim = SimConfig(size=32)
    backend = NoGoalsIn(make_backend(sim), bad)
    return FurnLiftEnv(sim, TaskConfig(scenes=scenes), backend=backend, seed=seed, frames=False), backend


def test_a_scene_gets_ten_tries_then_the_episode_moves_to_another_scene(caplog) -> None:
    env, backend = _env({BAD}, f"{BAD},{GOOD}", seed=0)
    with caplog.at_level(logging.WARNING, logger="colman.tasks.env"):
        for seed in range(6):  # some of these draw the bad scene first
            env.reset(seed=seed)
            assert env.task.spec.scene == GOOD
    bad_runs = [r for r in caplog.records if BAD in r.getMessage()]
    assert bad_runs and all("trying a new scene" in r.getMessage() for r in bad_runs)
    assert f"in {SCENE_TRIES} tries" in bad_runs[0].getMessage()
    assert backend.resets.count(BAD) == SCENE_TRIES * len(bad_runs)  # one reset per try, 10 per visit
    env.close()


def test_a_scene_alone_raises_after_its_tries_and_the_env_gives_up_with_one_line() -> None:
    sim = SimConfig(size=32)
    backend = NoGoalsIn(make_backend(sim), {BAD})
    task = FurnLiftTask(backend, sim, TaskConfig(scenes=BAD))
    with pytest.raises(EpisodeDrawError, match=f"in {SCENE_TRIES} tries"):
        task.sample(BAD, np.random.default_rng(0))
    assert backend.resets.count(BAD) == SCENE_TRIES
    env, backend = _env({BAD}, BAD, seed=0)
    with pytest.raises(DataError) as err:
        env.reset(seed=1)
    msg = str(err.value)
    assert f"({FAILED_DRAWS_PER_SCENE} scene draws in a row had no episode)" in msg and "\n" not in msg
    assert "lower --min-pickup-distance" in msg
    assert backend.resets.count(BAD) == FAILED_DRAWS_PER_SCENE * SCENE_TRIES  # 20 tries with one scene, as before
    env.close()
