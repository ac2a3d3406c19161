"""Audit findings on the FurnLift ParallelEnv: bad actions are refused, not reinterpreted."""

from __future__ import annotations

import numpy as np
import pytest

from colman.tasks.env import make_env


@pytest.fixture(scope="module")
def env():
    e = make_env(scenes="FloorPlan221", size=16, seed=0, frames=False, max_agent_steps=40)
    yield e
    e.close()


@pytest.mark.parametrize("bad", [-1, 5, 2.7, "4", None])
def test_an_action_that_is_not_an_index_in_range_is_refused(env, bad):
    # -1 used to run Pickup (the last action) and 2.7 RotateRight, with their rewards, without a word
    env.reset(seed=0)
    with pytest.raises(ValueError, match="agent_0 is not an integer in 0..4"):
        env.step({"agent_0": bad, "agent_1": 3})
    assert env.task.counters.agent_steps == 0  # nothing ran


def test_integer_like_actions_are_accepted_and_a_missing_agent_is_named(env):
    env.reset(seed=0)
    _, rew, _, _, _ = env.step({"agent_0": np.int64(4), "agent_1": np.array(3)})
    assert rew["agent_0"] == pytest.approx(-0.13) and rew["agent_1"] == pytest.approx(-0.01)
    with pytest.raises(ValueError, match="agent_1 has none"):
        env.step({"agent_0": 0})


def test_an_impossible_minimum_pickup_distance_says_which_setting_to_change():
    # the message said only "no reachable goal pair after 20 tries; leave this scene out"
    from colman.errors import DataError

    e = make_env(scenes="FloorPlan221", size=16, seed=0, frames=False, min_pickup_distance=60)
    try:
        with pytest.raises(
            DataError, match=r"60\+ grid steps apart in 10 tries; lower --min-pickup-distance, or leave"
        ):
            e.reset()
    finally:
        e.close()
