"""What the tests and the benchmarks share: reference rules they check or time colman against, and the states they
probe it on.

Nothing in the library imports it: pyproject.toml's layer contract puts it beside ``hpc`` and ``study``, above every
layer the library is made of.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from colman.tasks.posegraph import PoseGraph, step_cell, step_rotation


def successors_edge_by_edge(g: PoseGraph) -> np.ndarray:
    """The successor table by its definition: per node and action, the move's cell if reachable, the turn's pose.

    ``PoseGraph.succ`` builds the same table on whole columns; tests/unit/test_task_posegraph_tables.py holds the
    two equal and bench/expert_scenes.py times one against the other."""
    succ = np.full((len(g.actions), g.n + 1), g.n, dtype=np.int32)
    for c, ci in g.index.items():
        for r in range(4):
            for ai, a in enumerate(g.actions):
                dest = step_cell(c, r, a)
                if dest is None:
                    succ[ai, ci * 4 + r] = ci * 4 + step_rotation(r, a)
                elif dest in g.index:
                    succ[ai, ci * 4 + r] = g.index[dest] * 4 + r
    return succ


def near_starts(expert: Any, rng: np.random.Generator, count: int, far: int = 6) -> list[list[int]]:
    """Start states by the goals: agent 0 a few steps from a goal pose, agent 1 in a neighbouring cell.

    From there the bounded joint search is long and ties are common (the expert's golden test,
    tests/unit/test_task_expert_golden.py, and bench/eval.py's ``joint_search_near_ms``)."""
    g = expert.graph
    each = expert.to_each_goal()
    out: list[list[int]] = []
    for _ in range(50 * count):
        if len(out) == count:
            break
        i = int(rng.integers(expert.goals.size))
        near = np.flatnonzero((each[i] >= 1) & (each[i] <= far))
        if near.size == 0:
            continue
        a = int(rng.choice(near))
        cx, cz = g.cell_of(a)
        dx, dz = ((0, 1), (1, 0), (0, -1), (-1, 0))[int(rng.integers(4))]
        if not g.has_cell((cx + dx, cz + dz)):
            continue
        out.append([a, g.node((cx + dx, cz + dz), int(rng.integers(4)))])
    return out
