"""The pose graph and the shortest-path expert over abstract grids (no simulator)."""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np
import pytest

from colman.tasks.expert import ExpertPlanner
from colman.tasks.posegraph import UNREACHABLE, PoseGraph, step_cell, step_rotation
from colman.tasks.rules import ACTION_SETS

CODE = ACTION_SETS["code"]
PAPER = ACTION_SETS["paper"]


def _room(w: int, h: int, walls: set[tuple[int, int]] = frozenset()) -> list[tuple[int, int]]:
    return [(x, z) for x in range(w) for z in range(h) if (x, z) not in walls]


def test_rotation_edge_270_to_0_exists_both_ways():
    g = PoseGraph([(0, 0)], CODE)
    assert g.distances_from(g.node((0, 0), 3))[g.node((0, 0), 0)] == 1  # RotateRight 270 -> 0
    assert g.distances_from(g.node((0, 0), 0))[g.node((0, 0), 3)] == 1  # RotateLeft 0 -> 270
    assert g.distances_from(g.node((0, 0), 0))[g.node((0, 0), 2)] == 2


def test_moves_follow_ai2thor_yaw_and_strafing_directions():
    assert step_cell((0, 0), 0, "MoveAhead") == (0, 1)  # yaw 0 faces +z
    assert step_cell((0, 0), 1, "MoveAhead") == (1, 0)  # yaw 90 faces +x
    assert step_cell((0, 0), 0, "MoveRight") == (1, 0) and step_cell((0, 0), 0, "MoveLeft") == (-1, 0)
    assert step_cell((0, 0), 0, "RotateLeft") is None and step_rotation(0, "RotateLeft") == 3


def test_corridor_distances_worked_by_hand():
    g = PoseGraph([(x, 0) for x in range(3)], CODE)
    d = g.distances_from(g.node((0, 0), 0))
    assert d[g.node((2, 0), 1)] == 3  # RotateRight, MoveAhead, MoveAhead
    assert d[g.node((2, 0), 3)] == 5  # ... then turn around: two more rotations
    assert d[g.node((1, 0), 0)] == 3  # RotateRight, MoveAhead, RotateLeft
    # the paper's strafing moves: MoveRight twice
    gp = PoseGraph([(x, 0) for x in range(3)], PAPER)
    assert gp.distances_from(gp.node((0, 0), 0))[gp.node((2, 0), 0)] == 2
    # distances_to is the reverse search; a blocked cell is a wall
    to = g.distances_to([g.node((2, 0), 1)])
    assert to[g.node((0, 0), 0)] == 3
    assert g.distances_to([g.node((2, 0), 1)], blocked_cells=[(1, 0)])[g.node((0, 0), 0)] == UNREACHABLE


def test_disconnected_cells_are_unreachable():
    g = PoseGraph([(0, 0), (5, 5)], CODE)
    assert g.distances_from(g.node((0, 0), 0))[g.node((5, 5), 0)] == UNREACHABLE


def test_goal_pair_minimises_joint_steps_then_their_sum():
    # goal cells A, C, D on a line and B off it; valid pairs (>= 8 apart): A-B, A-D, C-D, D-B (A-C, C-B are too close)
    g = PoseGraph(_room(12, 6), CODE)
    A, C, B, D = (g.node(c, 1) for c in [(0, 0), (3, 0), (8, 5), (11, 0)])  # sorted node order: A, C, B, D
    p = ExpertPlanner(g, [A, B, C, D], 8, CODE)
    a0, a1 = g.node((1, 1), 0), g.node((6, 3), 0)
    p._from[a0] = np.array([0, 20, 20, 5])  # hand-set steps of agent 0 to A, C, B, D
    p._from[a1] = np.array([20, 5, 9, 20])  # ... and of agent 1
    # (A, B): max(0, 9) = 9 joint steps, sum 9 -- the smallest sum, Cordial Sync's choice;
    # (D, C): max(5, 5) = 5 joint steps, sum 10 -- the shortest episode, colman's choice
    assert p.best_pair([a0, a1]) == (D, C)
    assert p.optimal_joint_steps([a0, a1]) == 5
    # a new graph: the experts of one graph share their goal pair answers, and these distances are hand-set
    g = PoseGraph(_room(12, 6), CODE)
    p = ExpertPlanner(g, [A, B, C, D], 8, CODE)
    p._from[a0] = np.array([0, 20, 20, 5])
    p._from[a1] = np.array([20, 5, 5, 20])  # now (A, B) takes max(0, 5) = 5 steps with sum 5: the tie-break picks it
    assert p.best_pair([a0, a1]) == (A, B)
    assert p.drop_pair([A, B]) and p.best_pair([a0, a1]) == (D, C)  # a pair that failed is not tried again


# ---- an abstract world to run the expert in: agents block each other, moves run agent 0 first -------------------
def _run(graph: PoseGraph, goals: set[int], starts: list[int], min_dist: int, cap: int = 200) -> int | None:
    """Joint steps the expert needs to lift (None: never); 'visible' means standing on a goal pose."""
    planner = ExpertPlanner(graph, sorted(goals), min_dist, CODE)
    nodes = list(starts)
    for t in range(1, cap + 1):
        cells = [graph.cell_of(n) for n in nodes]
        far = abs(cells[0][0] - cells[1][0]) + abs(cells[0][1] - cells[1][1]) >= min_dist
        hold = all(n in goals for n in nodes) and far
        acts = planner.actions_for(nodes, hold)
        if hold and acts == ("Pickup", "Pickup"):
            return t
        for i, a in enumerate(acts):
            nxt = graph.successor(nodes[i], a)
            if nxt is not None and graph.cell_of(nxt) != graph.cell_of(nodes[1 - i]):
                nodes[i] = nxt
    return None


def _joint_optimum(graph: PoseGraph, goals: set[int], starts: list[int], min_dist: int) -> int:
    """Brute-force BFS over joint states (with blocking) to the first state where a lift is possible."""
    start = tuple(starts)
    seen = {start: 0}
    queue = deque([start])
    while queue:
        s = queue.popleft()
        c = [graph.cell_of(n) for n in s]
        if all(n in goals for n in s) and abs(c[0][0] - c[1][0]) + abs(c[0][1] - c[1][1]) >= min_dist:
            return seen[s] + 1
        for a0, a1 in itertools.product(("MoveAhead", "RotateLeft", "RotateRight", "Pass"), repeat=2):
            n = list(s)
            for i, a in ((0, a0), (1, a1)):
                nxt = n[i] if a == "Pass" else graph.successor(n[i], a)
                if nxt is not None and graph.cell_of(nxt) != graph.cell_of(n[1 - i]):
                    n[i] = nxt
            t = tuple(n)
            if t not in seen:
                seen[t] = seen[s] + 1
                queue.append(t)
    raise AssertionError("no lift reachable")


def test_expert_matches_brute_force_joint_optimum_in_a_room_with_furniture():
    walls = {(3, 1), (3, 2), (4, 1), (4, 2)}  # a sofa in the middle
    g = PoseGraph(_room(9, 5, walls), CODE)
    # the "TV" sits at (4, 4) against the far wall: visible from poses facing it from row 3 ... row 4
    goals = {g.node((x, z), r) for x, z in [(0, 4), (1, 3), (7, 3), (8, 4), (0, 3), (8, 3)] for r in (0, 1, 3)}
    rng = np.random.default_rng(0)
    cells = g.cells
    checked = 0
    for _ in range(12):
        i, j = rng.choice(len(cells), size=2, replace=False)
        starts = [g.node(cells[i], int(rng.integers(4))), g.node(cells[j], int(rng.integers(4)))]
        planner = ExpertPlanner(g, sorted(goals), 8, CODE)
        expected = planner.optimal_joint_steps(starts)
        assert expected is not None
        got = _run(g, goals, starts, 8)
        assert got is not None, "the expert must lift"
        assert got == expected + 1  # joint steps = fewest steps to a valid pair, plus the Pickup step
        assert got == _joint_optimum(g, goals, starts, 8)
        checked += 1
    assert checked == 12


def test_first_move_steers_around_the_other_agent_or_waits():
    # a corridor z=0 with a bypass through row z=1 over x=3..5; the other agent stands at (4, 0)
    cells = [(x, 0) for x in range(10)] + [(x, 1) for x in (3, 4, 5)]
    g = PoseGraph(cells, CODE)
    p = ExpertPlanner(g, [g.node((9, 0), 1)], 8, CODE)
    target = g.node((9, 0), 1)
    assert p._first_move(g.node((2, 0), 1), target, occupied=(7, 7)) == "MoveAhead"  # nobody in the way
    assert p._first_move(g.node((3, 0), 1), target, occupied=(4, 0)) == "RotateLeft"  # turn to +z, take the bypass
    g2 = PoseGraph([(x, 0) for x in range(10)], CODE)  # no bypass: wait for the other agent
    p2 = ExpertPlanner(g2, [g2.node((9, 0), 1)], 8, CODE)
    assert p2._first_move(g2.node((3, 0), 1), g2.node((9, 0), 1), occupied=(4, 0)) == "Pass"


def test_expert_passes_and_picks_up_at_once_when_conditions_hold():
    g = PoseGraph(_room(10, 1), CODE)
    goals = {g.node((0, 0), 1), g.node((9, 0), 0)}
    p = ExpertPlanner(g, sorted(goals), 8, CODE)
    assert p.actions_for([g.node((0, 0), 1), g.node((9, 0), 3)], True) == ("Pickup", "Pickup")
    # one agent on its goal waits (Pass) while the other turns: 270 -> 0 is one RotateRight, not three RotateLefts
    assert p.actions_for([g.node((0, 0), 1), g.node((9, 0), 3)], False) == ("Pass", "RotateRight")
    # walking: agent 1 faces its goal cell
    assert p.actions_for([g.node((0, 0), 1), g.node((8, 0), 1)], False) == ("Pass", "MoveAhead")


@pytest.mark.parametrize(
    "walls, goals, starts, local_steps",
    [
        # two cluttered rooms where one agent stands in the other's way (found by search against the brute force)
        ([(0, 1), (1, 2), (1, 3), (2, 4), (4, 4), (5, 3), (6, 4), (7, 1), (8, 0), (8, 3)],
         [((6, 0), 2), ((8, 2), 2), ((8, 1), 3), ((2, 2), 3), ((2, 3), 3), ((2, 1), 2)],
         [((7, 0), 0), ((6, 0), 2)], 14),
        ([(0, 0), (1, 0), (1, 4), (2, 4), (4, 1), (5, 0), (5, 1), (8, 3), (8, 4)],
         [((3, 4), 1), ((6, 1), 3), ((4, 3), 1), ((0, 4), 2), ((0, 1), 3), ((4, 0), 0)],
         [((8, 1), 3), ((6, 0), 3)], 17),
    ],
)  # fmt: skip
def test_joint_plan_reaches_the_joint_optimum_when_agents_obstruct_each_other(walls, goals, starts, local_steps,
                                                                              monkeypatch):  # fmt: skip
    import colman.tasks.expert as expert_mod

    g = PoseGraph(_room(9, 5, set(walls)), CODE)
    goal_nodes = {g.node(c, r) for c, r in goals}
    start_nodes = [g.node(c, r) for c, r in starts]
    best = _joint_optimum(g, goal_nodes, start_nodes, 8)
    assert _run(g, goal_nodes, start_nodes, 8) == best
    monkeypatch.setattr(expert_mod, "joint_plan_bounded", lambda *a, **k: None)  # the local rule alone loses a step
    assert _run(g, goal_nodes, start_nodes, 8) == local_steps == best + 1
