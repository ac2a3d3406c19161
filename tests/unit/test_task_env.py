"""The FurnLift ParallelEnv on the embedded simulator: PettingZoo's conformance test, replay, expert, make_env;
actions that are not an index in range are refused, not reinterpreted."""

from __future__ import annotations

import numpy as np
import pytest

from colman.errors import ConfigError, DataError
from colman.tasks.env import FurnLiftEnv, make_env


@pytest.fixture(scope="module")
def env():
    e = make_env(scenes="FloorPlan221,FloorPlan226", size=32, seed=3, max_agent_steps=40)
    yield e
    e.close()


def test_parallel_api_test_passes(env):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(env, num_cycles=60)


def test_spaces_observations_and_episode_record(env):
    obs, infos = env.reset(seed=5)
    assert set(obs) == {"agent_0", "agent_1"} and obs["agent_0"]["rgb"].shape == (32, 32, 3)
    assert obs["agent_0"]["rgb"].dtype == np.uint8 and obs["agent_0"]["rgb"].any()
    assert env.action_names == ("MoveAhead", "RotateLeft", "RotateRight", "Pass", "Pickup")
    steps = 0
    while env.agents:
        _, rew, term, trunc, infos = env.step({a: 1 for a in env.agents})  # both keep turning left
        steps += 1
        assert rew["agent_0"] == pytest.approx(-0.01)
    assert steps == 20 and trunc["agent_0"] and not term["agent_0"]  # 40 agent-steps = 20 joint steps
    rec = infos["agent_0"]["episode"]
    assert rec["ep_length"] == 40 and rec["success"] == 0.0
    assert rec["reward"] == pytest.approx(-0.4)  # summed over the agents: 2 x 20 joint steps x -0.01
    with pytest.raises(RuntimeError):
        env.step({"agent_0": 0, "agent_1": 0})


def test_reset_with_a_spec_replays_the_episode(env):
    obs1, _ = env.reset(seed=11)
    spec = env.episode
    pos1 = [env.task.agent_xz(i) for i in range(2)]
    env.reset(seed=99)
    obs2, _ = env.reset(options={"episode": spec.to_dict()})
    assert [env.task.agent_xz(i) for i in range(2)] == pos1
    assert env.task.tv_xz == pytest.approx(env.task.tv_xz) and env.episode.scene == spec.scene
    np.testing.assert_array_equal(obs1["agent_0"]["rgb"], obs2["agent_0"]["rgb"])


def test_expert_lifts_with_the_bfs_optimal_length():
    e = make_env(scenes="FloorPlan222", seed=1, frames=False)
    exact = 0
    try:
        for seed in range(3):
            e.reset(seed=seed)
            opt = e.task.optimal_joint_steps
            while e.agents:
                acts = e.expert_actions()
                _, _, term, _, infos = e.step(acts)
            rec = infos["agent_0"]["episode"]
            assert rec["success"] == 1.0 and term["agent_0"] and rec["optimal_agent_steps"] == 2 * (opt + 1)
            # the BFS optimum ignores the other agent; one blocking the way costs a step (rare, see docs/task.md)
            assert 2 * (opt + 1) <= rec["ep_length"] <= 2 * (opt + 1) + 4
            exact += rec["ep_length"] == 2 * (opt + 1)
        assert exact >= 2
    finally:
        e.close()


def test_static_scene_keeps_the_scene_tv():
    e = make_env(scenes="FloorPlan223", dynamic=False, size=16, seed=0)
    try:
        e.reset()
        types = {o["objectId"]: o["objectType"] for o in e.task.backend.last_event.metadata["objects"]}
        assert types[e.task.tv_id] == "Television" and e.episode.tv is None
    finally:
        e.close()


def test_make_env_options_and_bad_values():
    e = make_env(scenes="living-val", action_set="paper", visibility_distance=1.5, horizon=30, size=16)
    assert e.action_names[-2:] == ("MoveLeft", "MoveRight") and e.action_space("agent_0").n == 7
    assert e.sim.visibility_distance == 1.5 and e.sim.horizon == 30 and e.task_cfg.scene_type == "dynamic"
    with pytest.raises(ConfigError, match="unknown option"):
        make_env(colour="red")
    with pytest.raises(ConfigError):
        make_env(scenes="FloorPlan1")
    with pytest.raises(ConfigError, match="2 agents"):
        _ = FurnLiftEnv(make_env(agents=3).sim).task


def test_render_mode_and_scene_lists_follow_the_pettingzoo_convention():
    import warnings

    e = make_env(scenes=["FloorPlan221", "living-val"], size=16, seed=0, render_mode="rgb_array")
    assert e.render_mode == "rgb_array" and e.scenes[0] == "FloorPlan221" and len(e.scenes) == 5
    e.reset(seed=0)
    frame = e.render()
    assert frame.shape == (16, 32, 3) and frame.dtype == np.uint8
    e.close()
    plain = make_env(scenes="FloorPlan221", size=16, seed=0)
    plain.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert plain.render() is None
    assert any("render_mode" in str(w.message) for w in caught)
    plain.close()
    with pytest.raises(ConfigError, match="render_mode 'human'"):
        make_env(render_mode="human")


def test_supersuit_vectorises_the_env_as_documented():
    ss = pytest.importorskip("supersuit")  # the [vec] extra (also in [dev])
    env = make_env(scenes="FloorPlan221", size=16, seed=0, max_agent_steps=6, render_mode="rgb_array")
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="gymnasium")
    assert venv.num_envs == 4
    obs, _ = venv.reset(seed=0)
    assert obs["rgb"].shape == (4, 16, 16, 3)
    ended = False
    for _ in range(3):  # 6 agent-steps = 3 joint steps: every copy truncates on the third
        obs, rewards, term, trunc, _ = venv.step(np.zeros(venv.num_envs, dtype=int))
        assert rewards.shape == (4,)
        ended = ended or bool(np.all(trunc | term))
    assert ended
    venv.close()


@pytest.fixture(scope="module")
def bare_env():
    """One scene, no frames: for the action checks."""
    e = make_env(scenes="FloorPlan221", size=16, seed=0, frames=False, max_agent_steps=40)
    yield e
    e.close()


@pytest.mark.parametrize("bad", [-1, 5, 2.7, "4", None])
def test_an_action_that_is_not_an_index_in_range_is_refused(bare_env, bad):
    # -1 used to run Pickup (the last action) and 2.7 RotateRight, with their rewards, without a word
    bare_env.reset(seed=0)
    with pytest.raises(ValueError, match="agent_0 is not an integer in 0..4"):
        bare_env.step({"agent_0": bad, "agent_1": 3})
    assert bare_env.task.counters.agent_steps == 0  # nothing ran


def test_integer_like_actions_are_accepted_and_a_missing_agent_is_named(bare_env):
    bare_env.reset(seed=0)
    _, rew, _, _, _ = bare_env.step({"agent_0": np.int64(4), "agent_1": np.array(3)})
    assert rew["agent_0"] == pytest.approx(-0.13) and rew["agent_1"] == pytest.approx(-0.01)
    with pytest.raises(ValueError, match="agent_1 has none"):
        bare_env.step({"agent_0": 0})


def test_an_impossible_minimum_pickup_distance_says_which_setting_to_change():
    # the message said only "no reachable goal pair after 20 tries; leave this scene out"
    e = make_env(scenes="FloorPlan221", size=16, seed=0, frames=False, min_pickup_distance=60)
    try:
        with pytest.raises(
            DataError, match=r"60\+ grid steps apart in 10 tries; lower --min-pickup-distance, or leave"
        ):
            e.reset()
    finally:
        e.close()
