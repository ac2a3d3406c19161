"""The easy FurnLift configuration of the learning test (``TaskConfig.max_start_steps``): starts near a valid goal
pair, exactly as documented; off by default, so the paper's sampling and the fixed-set cache names are unchanged."""

from __future__ import annotations

import numpy as np

from colman.config import SimConfig, TaskConfig
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import episode_key
from colman.tasks.posegraph import PoseGraph
from colman.tasks.start_sampling import near_goal_nodes


def _corridor() -> PoseGraph:
    return PoseGraph([(x, 0) for x in range(12)], ["MoveAhead", "RotateLeft", "RotateRight"])


def test_near_goal_nodes_lie_within_k_steps_of_one_valid_pair():
    g = _corridor()
    # goal poses: cells 0 and 11 facing +x (rotation index 1); only (0, 11) and (11, 0) are 8+ apart
    goals = np.array([g.node((0, 0), 1), g.node((2, 0), 1), g.node((11, 0), 1)])
    cells = np.array([[0, 0], [2, 0], [11, 0]])
    valid = np.abs(cells[:, None, 0] - cells[None, :, 0]) >= 8
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(200):
        nodes = near_goal_nodes(g, goals, valid, 2, rng)
        if nodes is None:  # both draws on one cell: the caller draws again
            continue
        seen += 1
        assert nodes[0] // 4 != nodes[1] // 4
        d0 = [int(g.distances_to([int(t)])[nodes[0]]) for t in goals]
        d1 = [int(g.distances_to([int(t)])[nodes[1]]) for t in goals]
        assert any(valid[i, j] and d0[i] <= 2 and d1[j] <= 2 for i in range(3) for j in range(3)), (nodes, d0, d1)
    assert seen > 150
    # k = 0: the agents start on the goal poses of a valid pair
    n0, n1 = near_goal_nodes(g, goals, valid, 0, rng)  # type: ignore[misc]
    assert {n0, n1} == {int(goals[0]), int(goals[2])}
    assert near_goal_nodes(g, goals, np.zeros_like(valid), 3, rng) is None


def test_easy_episodes_start_within_k_joint_steps_and_default_is_off():
    assert TaskConfig().max_start_steps == 0
    sim = SimConfig()
    assert "max_start_steps" not in episode_key(sim, TaskConfig())  # the paper-sampling cache files keep their names
    assert episode_key(sim, TaskConfig(max_start_steps=3))["max_start_steps"] == 3
    easy = FurnLiftEnv(sim, TaskConfig(scenes="FloorPlan201", scene_type="static", max_start_steps=2), seed=0)
    steps = []
    for e in range(6):
        easy.reset(seed=e)
        steps.append(easy.task.optimal_joint_steps)
        assert easy.episode is not None and easy.episode.extra["optimal_joint_steps"] == steps[-1]
    assert all(s is not None and s <= 2 for s in steps), steps
    easy.close()


def test_static_scene_memo_gives_the_same_episode():
    """The second reset of a static scene reuses its pose graph and goal poses: the episode is identical."""
    task = TaskConfig(scenes="FloorPlan201", scene_type="static")
    a = FurnLiftEnv(SimConfig(), task)
    a.reset(seed=5)
    first = a.episode
    a.reset(seed=6)  # memo filled
    a.reset(seed=5)
    again = a.episode
    assert first is not None and again is not None
    assert "FloorPlan201" in a.task._memo
    assert first == again and first.extra == again.extra
    b = FurnLiftEnv(SimConfig(), task)  # a fresh task (no memo) agrees too
    b.reset(seed=6)
    assert b.episode is not None and b.episode.extra["goals"] == first.extra["goals"]
    a.close()
    b.close()
