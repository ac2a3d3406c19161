"""Breadth-first search over the two agents' *joint* poses, with the simulator's blocking rule.

The expert's per-agent shortest paths ignore the other agent. When one agent stands in the other's way, this
search finds the fewest joint steps to a valid goal pair under the real dynamics: agent 0's action runs first,
then agent 1's; a move into the cell the other agent occupies at that moment fails (the agent stays). The state
space is (number of poses)^2, a few million for a living room, searched level by level with numpy in well under
a second; the expert only calls it when the agents are about to obstruct each other (about 1% of episodes).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from colman.tasks.posegraph import PoseGraph
from colman.tasks.rules import PASS

#: The largest joint state space searched (states); beyond it the expert keeps its local rule.
MAX_STATES = 16_000_000


def joint_plan(
    graph: PoseGraph, goals: np.ndarray, valid: np.ndarray, start: Sequence[int]
) -> dict[tuple[int, int], tuple[str, str]] | None:
    """{joint state: joint action} along one shortest joint path from ``start`` to a valid goal pair.

    goals: goal pose nodes; valid[i, j]: (goals[i] for agent 0, goals[j] for agent 1) is a usable pair.
    Returns None when no valid pair can be reached or the state space is too large.
    """
    n = graph.n
    if n * n > MAX_STATES or goals.size == 0:
        return None
    names = (PASS, *graph.actions)
    k = len(names)
    ident = np.arange(n, dtype=np.int64)
    succ = np.vstack([ident] + [np.where(graph.succ[i, :n] == n, ident, graph.succ[i, :n]) for i in range(k - 1)])
    cell = ident // 4
    goal_index = np.full(n, -1, dtype=np.int64)
    goal_index[goals] = np.arange(goals.size)
    parent = np.full(n * n, -1, dtype=np.int32 if n * n < 2**31 else np.int64)
    how = np.zeros(n * n, dtype=np.uint8)
    s = int(start[0]) * n + int(start[1])
    parent[s] = s
    frontier = np.array([s], dtype=np.int64)
    target = None
    while frontier.size:
        f0, f1 = frontier // n, frontier % n
        g0, g1 = goal_index[f0], goal_index[f1]
        both = (g0 >= 0) & (g1 >= 0)
        hit = np.zeros(frontier.size, dtype=bool)
        hit[both] = valid[g0[both], g1[both]]
        if hit.any():
            target = int(frontier[int(np.argmax(hit))])
            break
        keys, parents, hows = [], [], []
        for a0 in range(k):
            m0 = succ[a0][f0]
            m0 = np.where(cell[m0] == cell[f1], f0, m0)  # blocked by agent 1 where it stands now
            for a1 in range(k):
                m1 = succ[a1][f1]
                m1 = np.where(cell[m1] == cell[m0], f1, m1)  # blocked by agent 0 where it stands after its move
                keys.append(m0 * n + m1)
                parents.append(frontier)
                hows.append(np.full(frontier.size, a0 * k + a1, dtype=np.uint8))
        key, par, hw = np.concatenate(keys), np.concatenate(parents), np.concatenate(hows)
        new = parent[key] < 0
        key, first = np.unique(key[new], return_index=True)  # first occurrence: deterministic parent
        parent[key] = par[new][first]
        how[key] = hw[new][first]
        frontier = key
    if target is None:
        return None
    plan: dict[tuple[int, int], tuple[str, str]] = {}
    node = target
    while node != s:
        p = int(parent[node])
        a = int(how[node])
        plan[(p // n, p % n)] = (names[a // k], names[a % k])
        node = p
    return plan
