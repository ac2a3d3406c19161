"""The expert's cheap paths: batched goal distance maps, the bounded joint search, the per-state cache."""

from __future__ import annotations

import numpy as np

from colman.tasks.expert import ExpertPlanner
from colman.tasks.joint_plan import joint_plan, joint_plan_bounded, lower_bound
from colman.tasks.posegraph import PoseGraph
from colman.tasks.rules import ACTION_SETS, PASS

CODE = ACTION_SETS["code"]
PAPER = ACTION_SETS["paper"]


def _cluttered(seed: int, actions=CODE) -> tuple[PoseGraph, list[int]]:
    rng = np.random.default_rng(seed)
    cells = [(x, z) for x in range(9) for z in range(5) if rng.random() > 0.2]
    g = PoseGraph(cells, actions)
    goals = sorted(int(x) for x in rng.choice(g.n, 10, replace=False))
    return g, goals


def _run(graph: PoseGraph, start, plan) -> tuple[int, tuple[int, int]]:
    """(joint steps along a plan under the blocking rule (agent 0 first), the state it ends on)."""
    state, steps = tuple(start), 0
    while state in plan:
        nodes = list(state)
        for i, a in enumerate(plan[state]):
            nxt = nodes[i] if a == PASS else graph.successor(nodes[i], a)
            if nxt is not None and nxt // 4 != nodes[1 - i] // 4:
                nodes[i] = nxt
        state, steps = tuple(nodes), steps + 1
    return steps, state


def _walk(graph: PoseGraph, start, plan) -> int:
    return _run(graph, start, plan)[0]


def test_batched_goal_distances_equal_one_search_per_goal():
    for actions in (CODE, PAPER):
        g, goals = _cluttered(3, actions)
        each = g.distances_to_each(goals)
        assert each.shape == (len(goals), g.n)
        assert np.array_equal(each, np.stack([g.distances_to([t]) for t in goals]))
        assert g.distances_to_each(goals) is each  # cached with the graph
        many = sorted(int(x) for x in np.random.default_rng(4).choice(g.n, 70, replace=False))  # two 64-bit words
        assert np.array_equal(g.distances_to_each(many), np.stack([g.distances_to([t]) for t in many]))
    g = PoseGraph([(x, 0) for x in range(3)], CODE)
    # hand-worked: from (0, 0) facing +z to (2, 0) facing +x: RotateRight, MoveAhead, MoveAhead
    assert g.distances_to_each([g.node((2, 0), 1)])[0, g.node((0, 0), 0)] == 3


def test_bounded_joint_search_is_as_short_as_the_full_one():
    checked = found = 0
    for seed in range(6):
        g, goals = _cluttered(seed)
        goal_arr = np.asarray(goals, dtype=np.int64)
        cells = np.asarray([g.cell_of(t) for t in goals])
        valid = np.abs(cells[:, None, :] - cells[None, :, :]).sum(axis=2) >= 6
        each = g.distances_to_each(goals)
        rng = np.random.default_rng(seed)
        for _ in range(8):
            a, b = rng.choice(len(g.cells), 2, replace=False)
            start = [int(a) * 4 + int(rng.integers(4)), int(b) * 4 + int(rng.integers(4))]
            full = joint_plan(g, goal_arr, valid, start)
            fast = joint_plan_bounded(g, goal_arr, valid, start, each)
            assert (full is None) == (fast is None)
            checked += 1
            if full is not None:
                found += 1
                assert _walk(g, start, fast) == _walk(g, start, full) == len(full)
                assert len(fast) >= lower_bound(each, valid, start)
    assert checked == 48 and found > 30


def test_bounded_joint_search_gives_up_past_its_budget():
    g = PoseGraph([(x, 0) for x in range(10)], CODE)  # a corridor: the agents can never pass each other
    goals = np.asarray([g.node((9, 0), 1), g.node((0, 0), 3)], dtype=np.int64)
    valid = np.array([[False, True], [False, False]])  # agent 0 must reach x=9, agent 1 x=0
    start = [g.node((2, 0), 1), g.node((6, 0), 3)]
    each = g.distances_to_each(goals)
    assert joint_plan(g, goals, valid, start) is None  # impossible under blocking
    assert joint_plan_bounded(g, goals, valid, start, each) is None  # the whole joint space searched: none
    assert joint_plan_bounded(g, goals, valid, start, each, budget=50) is None  # gave up early


def test_expert_caches_its_action_per_joint_state_and_forgets_it_when_a_pair_fails():
    g = PoseGraph([(x, 0) for x in range(10)], CODE)
    goals = [g.node((0, 0), 1), g.node((9, 0), 0), g.node((9, 0), 3)]
    p = ExpertPlanner(g, goals, 8, CODE)
    s = [g.node((0, 0), 1), g.node((9, 0), 3)]
    first = p.actions_for(s, False)  # the pair (0,0)-(9,0 facing 270) fails here: dropped, re-planned
    assert first == (PASS, "RotateRight") and p._memo[tuple(s)] == first
    assert p.actions_for(s, False) == first
    assert p.drop_pair([g.node((0, 0), 1), g.node((9, 0), 0)]) and not p._memo
    # now only the swapped pairs are left: the cached action is not reused, agent 0 heads for x=9 at once
    assert p.actions_for(s, False) == ("MoveAhead", "MoveAhead") != first


def _within_by_matrix_product(to_goal, valid, a0, a1, t):
    """The bound test as first written: a product over goal pairs per call (kept here as the reference)."""
    near0 = to_goal[:, a0] <= t
    near1 = (to_goal[:, a1] <= t).astype(np.float32)
    return (near0 & ((valid.astype(np.float32) @ near1) > 0)).any(axis=0)


def test_partner_distance_gives_the_bound_test_of_the_matrix_product():
    from colman.tasks.expert import nearest_partner
    from colman.tasks.joint_plan import _within, partner_distance
    from colman.tasks.posegraph import UNREACHABLE

    # hand-worked: goal 0's only valid partner is goal 1, goal 1 has none
    to_goal = np.array([[0, 3, UNREACHABLE], [2, 1, 5]], dtype=np.int32)
    valid = np.array([[False, True], [False, False]])
    partner = partner_distance(to_goal, valid)
    assert partner.tolist() == [[2, 1, 5], [UNREACHABLE] * 3]
    # state (node 0, node 1): goal 0 is 0 steps from agent 0, its partner 1 step from agent 1 -> h = 1
    assert _within(to_goal, partner, np.array([0]), np.array([1]), 1).tolist() == [True]
    assert _within(to_goal, partner, np.array([0]), np.array([1]), 0).tolist() == [False]
    rng = np.random.default_rng(0)
    for _ in range(50):
        goals, nodes = int(rng.integers(1, 12)), int(rng.integers(1, 30))
        to_goal = rng.integers(0, 9, (goals, nodes)).astype(np.int32)
        to_goal[rng.random((goals, nodes)) < 0.2] = UNREACHABLE
        valid = rng.random((goals, goals)) < 0.3
        a0, a1 = rng.integers(0, nodes, 40), rng.integers(0, nodes, 40)
        partner = partner_distance(to_goal, valid)
        for node in range(nodes):  # the expert takes nearest_partner from this table's columns once it has one
            assert np.array_equal(nearest_partner(to_goal[:, node].astype(np.int64), valid), partner[:, node])
        for t in range(10):
            assert np.array_equal(
                _within(to_goal, partner, a0, a1, t), _within_by_matrix_product(to_goal, valid, a0, a1, t)
            )


def test_a_dropped_pair_is_no_goal_of_the_next_joint_search():
    """drop_pair changes valid; the expert's cached partner distances must follow it."""
    g, goals = _cluttered(2)
    ex = ExpertPlanner(g, goals, 6, CODE)
    start = None
    for a in range(g.n):
        for b in range(g.n):
            if a // 4 != b // 4 and ex.best_pair([a, b]) is not None:
                plan = ex._joint_search([a, b])
                if plan:
                    start = [a, b]
                    break
        if start:
            break
    assert start is not None
    target = _run(g, start, ex._joint_search(start))[1]  # the valid pair the plan ends on
    assert ex.drop_pair(list(target))
    again = ex._joint_search(start)
    assert again is None or _run(g, start, again)[1] != target


def _first_min_of_pair_costs(d0, d1, valid):
    """The pair the expert heads for, by its definition: the first minimum of the whole cost table."""
    from colman.tasks.expert import _BIG
    from colman.tasks.posegraph import UNREACHABLE

    ok = valid & (d0[:, None] < UNREACHABLE) & (d1[None, :] < UNREACHABLE)
    cost = np.where(ok, np.maximum(d0[:, None], d1[None, :]) * _BIG + d0[:, None] + d1[None, :], np.iinfo(np.int64).max)
    flat = int(np.argmin(cost))
    return None if cost.flat[flat] == np.iinfo(np.int64).max else divmod(flat, cost.shape[1])


def test_best_goal_pair_is_the_first_minimum_of_the_cost_table():
    from colman.tasks.expert import best_goal_pair, nearest_partner
    from colman.tasks.posegraph import UNREACHABLE

    # hand-worked: pairs (0,1) and (2,1) both take 3 joint steps; (2,1) sums to 4 < 6, so it wins; (1,0) is shorter
    # (2 steps) but invalid
    d0 = np.array([3, 1, 1], dtype=np.int64)
    d1 = np.array([2, 3, 5], dtype=np.int64)
    valid = np.array([[False, True, False], [False, False, True], [False, True, False]])
    assert nearest_partner(d1, valid).tolist() == [3, 5, 3]
    assert best_goal_pair(d0, d1, valid) == (2, 1) == _first_min_of_pair_costs(d0, d1, valid)
    d0[2] = 3  # now (0,1) and (2,1) tie on both: the first row wins
    assert best_goal_pair(d0, d1, valid) == (0, 1)
    assert best_goal_pair(d0, np.full(3, UNREACHABLE, dtype=np.int64), valid) is None
    rng = np.random.default_rng(1)
    for _ in range(400):  # small distances: ties on both keys are the rule, not the exception
        g = int(rng.integers(1, 9))
        d0, d1 = rng.integers(0, 4, g), rng.integers(0, 4, g)
        d0[rng.random(g) < 0.2] = UNREACHABLE
        d1[rng.random(g) < 0.2] = UNREACHABLE
        valid = rng.random((g, g)) < 0.5
        assert best_goal_pair(d0, d1, valid) == _first_min_of_pair_costs(d0, d1, valid)


class _ListedEvent:
    """An event that has only metadata (as AI2-THOR's): tv_visible must read the objects list."""

    def __init__(self, ev) -> None:
        self.metadata = ev.metadata


def test_tv_visible_finds_the_tv_wherever_it_moves_in_the_objects_list():
    from colman.config import SimConfig, TaskConfig
    from colman.tasks.env import FurnLiftEnv

    env = FurnLiftEnv(SimConfig(), TaskConfig(), frames=False)
    try:
        env.reset(seed=3)
        task = env.task
        embedded = task._event
        rng = np.random.default_rng(0)
        seen = 0
        for _ in range(40):
            fast = [task.tv_visible(i) for i in range(2)]  # the embedded event's object_visible
            task._event = lambda i: _ListedEvent(embedded(i))
            for i in range(2):
                objects = task._event(i).metadata["objects"]
                scan = next(bool(o["visible"]) for o in objects if o["objectId"] == task.tv_id)
                task._tv_at = int(rng.integers(len(objects) + 2))  # a stale index (or past the end) is not trusted
                assert task.tv_visible(i) == scan == fast[i]
                assert objects[task._tv_at]["objectId"] == task.tv_id
                assert task.tv_visible(i) == scan  # and now from the remembered index
                seen += scan
            del task._event
            env.step({a: int(rng.integers(len(env.action_names))) for a in env.agents})
        assert seen > 0
        task.tv_id = "no such object"
        assert not task.tv_visible(0)
        task._event = lambda i: _ListedEvent(embedded(i))
        assert not task.tv_visible(0)
    finally:
        env.close()


def test_bound_tables_answer_as_the_bound_test():
    """BoundTables (transposed, capped, padded, the goal lookup at distance 0) against _within itself."""
    from colman.tasks.joint_plan import BoundTables, _within, partner_distance
    from colman.tasks.posegraph import UNREACHABLE

    rng = np.random.default_rng(2)
    lookups = 0
    for case in range(60):
        goals, nodes = int(rng.integers(1, 80)), int(rng.integers(1, 40))
        to_goal = rng.integers(0, 400 if case % 3 == 0 else 9, (goals, nodes)).astype(np.int32)
        to_goal[rng.random((goals, nodes)) < 0.2] = UNREACHABLE
        if case % 2 and goals <= nodes:  # distinct goal poses: each node is distance 0 from at most one goal
            to_goal[to_goal == 0] = 1
            to_goal[np.arange(goals), rng.choice(nodes, goals, replace=False)] = 0
        valid = rng.random((goals, goals)) < 0.3
        partner = partner_distance(to_goal, valid)
        tables = BoundTables(to_goal, partner)
        lookups += tables.single
        a0, a1 = rng.integers(0, nodes, 50), rng.integers(0, nodes, 50)
        assert np.array_equal(tables.at_goal(a0, a1), _within(to_goal, partner, a0, a1, 0))
        for t in (0, 1, 3, 8, 254, 255, 300, 500):
            assert np.array_equal(tables.within(a0, a1, t), _within(to_goal, partner, a0, a1, t)), (case, t)
    assert 10 < lookups < 50  # both ways of answering at distance 0 were tested


def test_a_furnlift_step_makes_no_objects_list():
    """The task's TV-visible questions (step, expert, info) go to the embedded event's object_visible."""
    from colman.config import SimConfig, TaskConfig
    from colman.tasks.env import FurnLiftEnv

    env = FurnLiftEnv(SimConfig(), TaskConfig(), frames=True)
    try:
        env.reset(seed=5)
        rng = np.random.default_rng(1)
        seen = 0
        for _ in range(60):
            env.task.expert_actions()
            _, _, term, trunc, info = env.step({a: int(rng.integers(4)) for a in env.agents})  # no Pickup
            events = env.task.backend.last_event.events
            assert not any(dict.__contains__(e.metadata, "objects") for e in events)
            seen += info["agent_0"]["tv_visible"] + info["agent_1"]["tv_visible"]
            if any(term.values()) or any(trunc.values()):
                env.reset(seed=6)
        assert seen > 0
    finally:
        env.close()
