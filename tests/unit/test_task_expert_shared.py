"""What experts on one pose graph share (issue 19): answers of pure functions of the graph and the goals, and of the
goals' own pair table while no pair was dropped; an expert that drops a pair keeps its answers to itself. And the
task's once-per-event reading of the state (poses, TV visibility, pickup conditions)."""

from __future__ import annotations

import numpy as np

from colman.config import SimConfig, TaskConfig
from colman.tasks.env import FurnLiftEnv
from colman.tasks.expert import ExpertPlanner
from colman.tasks.posegraph import PoseGraph
from colman.tasks.rules import ACTION_SETS, pickup_conditions

CODE = ACTION_SETS["code"]


def _cells(seed: int) -> list[tuple[int, int]]:
    rng = np.random.default_rng(seed)
    return [(x, z) for x in range(9) for z in range(5) if rng.random() > 0.2]


def _answers(p: ExpertPlanner, states: list[tuple[int, int]]) -> list:
    """Everything an expert says from each state as a fresh episode would: its pair, its joint search, its action."""
    out = []
    for s in states:
        out.append((p.best_pair(list(s)), p._joint_search(list(s)), p._first_move_clear(s[0], s[1], (0, 0))))
    return out


def test_experts_on_one_graph_answer_as_on_their_own_graph_also_after_one_drops_a_pair():
    cells = _cells(5)
    shared = PoseGraph(cells, CODE)
    rng = np.random.default_rng(1)
    goals = sorted(int(x) for x in rng.choice(shared.n, 12, replace=False))
    states = [(int(a), int(b)) for a, b in rng.integers(shared.n, size=(60, 2)) if a // 4 != b // 4]

    def fresh() -> ExpertPlanner:  # an expert on a graph of its own: nothing to share
        return ExpertPlanner(PoseGraph(cells, CODE), goals, 4, CODE)

    want = _answers(fresh(), states)
    first = ExpertPlanner(shared, goals, 4, CODE)
    assert _answers(first, states) == want
    # the first expert's episode drops every pair it heads for from a few states, then answers again
    dropped = fresh()
    for s in states[:8]:
        pair = first.best_pair(list(s))
        if pair is not None:
            assert first.drop_pair(list(pair)) and dropped.drop_pair(list(pair))
    assert not np.array_equal(first.valid, ExpertPlanner(PoseGraph(cells, CODE), goals, 4, CODE).valid)
    after = _answers(first, states)
    assert after == _answers(dropped, states) and after != want  # its own table's answers, not the shared ones
    # a later episode on the shared graph: the goals' own table again, and no answer of the dropped one
    later = ExpertPlanner(shared, goals, 4, CODE)
    assert later.valid.tolist() == fresh().valid.tolist()
    assert _answers(later, states) == want
    assert later._share is first._share and later._share.partner is not None  # it did share


def test_the_task_reads_each_state_once_and_again_after_any_backend_step():
    env = FurnLiftEnv(SimConfig(), TaskConfig(scenes="FloorPlan201", scene_type="static"), frames=False, seed=2)
    try:
        env.reset()
        task = env.task
        rng = np.random.default_rng(0)

        def from_scratch():
            nodes = [task.agent_node(i) for i in range(2)]
            vis = [task.tv_visible(i) for i in range(2)]
            cells = [task.graph.cell_of(n) for n in nodes]
            return pickup_conditions(vis, cells, task.task.min_pickup_distance), vis

        held = 0
        for t in range(200):
            cond, vis = from_scratch()
            assert task.conditions() == cond and [task.visible(i) for i in range(2)] == vis, t
            assert task.conditions() is task.conditions()  # read once for the event
            held += cond.hold
            if t % 7 == 0:  # a step the task does not make: the next read sees the new event
                task.backend.step(action="RotateRight", agentId=int(rng.integers(2)))
                assert task.conditions() == from_scratch()[0]
            acts = env.expert_actions()
            if acts is None or rng.random() < 0.2:
                acts = {a: int(rng.integers(len(env.action_names))) for a in env.agents}
            env.step(acts)
            if not env.agents:
                env.reset()
        assert held > 0  # the walk saw the conditions hold, not just fail
        # the infos' visibility does not need the poses: it reads on a graph that lacks the agents' cells too
        task.backend.step(action="RotateRight", agentId=0)
        task.graph = PoseGraph([(99, 99)], CODE)
        assert [task.visible(i) for i in range(2)] == [task.tv_visible(i) for i in range(2)]
    finally:
        env.close()


def test_shared_tables_that_start_afresh_change_no_answer(monkeypatch):
    import colman.tasks.expert as expert

    cells = _cells(8)
    rng = np.random.default_rng(4)
    g0 = PoseGraph(cells, CODE)
    goals = sorted(int(x) for x in rng.choice(g0.n, 10, replace=False))
    states = [(int(a), int(b)) for a, b in rng.integers(g0.n, size=(40, 2)) if a // 4 != b // 4]
    want = [_answers(ExpertPlanner(g0, goals, 3, CODE), states) for _ in range(2)]
    monkeypatch.setattr(expert, "SHARED_CAP", 3)
    monkeypatch.setattr(expert, "SHARED_ROWS_CAP", 2)
    g = PoseGraph(cells, CODE)
    got = []
    for _ in range(2):  # two episodes on one graph, the shared tables cleared again and again
        p = ExpertPlanner(g, goals, 3, CODE)
        got.append(_answers(p, states))
        assert len(p._share.moves) <= 3 and len(p._share.to) <= 2
    assert got == want
