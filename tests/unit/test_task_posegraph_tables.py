"""The pose graph's tables, built with whole-column numpy operations, against the edge-by-edge rule."""

from __future__ import annotations

import numpy as np

from colman.tasks.posegraph import PoseGraph
from colman.tasks.rules import ACTION_SETS, PASS, PICKUP
from colman.testing import successors_edge_by_edge


def test_successor_tables_follow_the_edge_rule_on_random_floors():
    rng = np.random.default_rng(0)
    action_sets = (ACTION_SETS["code"], ACTION_SETS["paper"], ("MoveBack", "RotateLeft", "MoveAhead"))
    for k in range(60):
        w, h = (int(v) for v in rng.integers(1, 14, 2))
        cells = [(x - 4, z - 9) for x in range(w) for z in range(h) if rng.random() > 0.3]  # negative cells too
        g = PoseGraph(cells, action_sets[k % 3])
        assert np.array_equal(g.succ, successors_edge_by_edge(g)), k
        for node in range(g.n):
            for a in (*g.actions, PASS, PICKUP):
                s = g.succ[g.actions.index(a), node] if a in g.actions else g.n
                assert g.successor(node, a) == (None if s == g.n else int(s))
    # hand-worked: cells (0, 0) and (1, 0); facing +x (rotation 1) MoveAhead goes to (1, 0), facing +z it is a wall
    g = PoseGraph([(1, 0), (0, 0)], ACTION_SETS["code"])
    assert g.successor(g.node((0, 0), 1), "MoveAhead") == g.node((1, 0), 1)
    assert g.successor(g.node((0, 0), 0), "MoveAhead") is None
    assert g.successor(g.node((0, 0), 0), "RotateLeft") == g.node((0, 0), 3)
    assert PoseGraph([], ACTION_SETS["code"]).n == 0


def test_grid_cells_round_each_point_as_the_task_does():
    from types import SimpleNamespace

    from colman.tasks.episode_setup import grid_cells
    from colman.tasks.furnlift import FurnLiftTask

    rng = np.random.default_rng(3)
    task = SimpleNamespace(_origin=(0.125, -0.05), grid=0.25)
    xs = [*rng.uniform(-6, 6, 300).tolist(), 0.125 + 0.125, 0.125 - 0.375, 0.125 + 0.625, 2.0, -3]
    zs = [*rng.uniform(-6, 6, 300).tolist(), -0.05 + 0.125, -0.05 - 0.125, 1.2, 2, -3.0]
    want = [FurnLiftTask.cell(task, x, z) for x, z in zip(xs, zs, strict=True)]
    assert grid_cells(task, xs, zs) == want
    assert want[300:303] == [(0, 0), (-2, 0), (2, 5)]  # halves round to even, as Python's round does
    assert grid_cells(task, [], []) == []
