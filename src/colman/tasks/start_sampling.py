"""Easy FurnLift episodes: start poses drawn near a valid goal pose pair (``--max-start-steps K``).

The paper (and colman's default) draws both start poses uniformly over the reachable cells, so most episodes need
tens of joint steps of search before the agents can lift the TV. For learning tests and curricula, ``K > 0``
draws instead: one valid goal pose pair (uniformly over the valid ordered pairs of the TV placement), then for each
agent a pose uniformly among those at most K steps (shortest pose-graph path) from its goal pose, on two different
cells. The expert then needs at most K joint steps to reach a valid pair (fewer when another pair is nearer;
blocking by the other agent can add a step or two). Not in the paper, Cordial Sync's code or the COLMAN code.
"""

from __future__ import annotations

import numpy as np

from colman.tasks.posegraph import PoseGraph


def near_goal_nodes(
    graph: PoseGraph, goals: np.ndarray, valid: np.ndarray, max_steps: int, rng: np.random.Generator
) -> tuple[int, int] | None:
    """Start nodes (agent 0, agent 1) at most ``max_steps`` from a random valid goal pair, or None.

    goals: the goal pose nodes; valid[i, j]: goal i for agent 0 and goal j for agent 1 form a valid pair.
    None when there is no valid pair, or when the two draws landed on the same cell (the caller draws again).
    """
    pairs = np.argwhere(valid)
    if len(pairs) == 0:
        return None
    gi, gj = pairs[int(rng.integers(len(pairs)))]
    nodes = []
    for g in (int(goals[gi]), int(goals[gj])):
        near = np.nonzero(graph.distances_to([g]) <= max_steps)[0]  # includes the goal pose itself
        nodes.append(int(near[int(rng.integers(len(near)))]))
    if nodes[0] // 4 == nodes[1] // 4:
        return None
    return nodes[0], nodes[1]
