"""The expert's planner as it was before issue 19's speed-up, kept for bench/eval.py's same-run baselines only.

``joint_plan_bounded`` filled its visited set in a dict from a Python loop and rebuilt the single-agent move tables
on every call; the planner took each goal pair as the first minimum of the whole goals x goals cost table and
searched the first move of a path afresh on every call. The actions and plans are the same as today's (the golden
test tests/unit/test_task_expert_golden.py holds both to them); only the cost differs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from colman.tasks.expert import ExpertPlanner
from colman.tasks.joint_plan import _within, lower_bound, partner_distance
from colman.tasks.posegraph import Cell, PoseGraph
from colman.tasks.rules import PASS

BUDGET = 200_000


def _single_agent_moves(graph: PoseGraph) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    n = graph.n
    names = (PASS, *graph.actions)
    ident = np.arange(n, dtype=np.int64)
    moves = [np.where(graph.succ[i, :n] == n, ident, graph.succ[i, :n]) for i in range(len(names) - 1)]
    return names, np.vstack([ident, *moves]), ident // 4


def joint_plan_bounded(
    graph: PoseGraph,
    goals: np.ndarray,
    valid: np.ndarray,
    start: Sequence[int],
    to_goal: np.ndarray,
    budget: int = BUDGET,
    partner: np.ndarray | None = None,
) -> dict[tuple[int, int], tuple[str, str]] | None:
    """The bounded joint search before issue 19 (what it finds: colman.tasks.joint_plan.joint_plan_bounded)."""
    n = graph.n
    h0 = lower_bound(to_goal, valid, start) if goals.size else None
    if h0 is None:
        return None
    if partner is None:
        partner = partner_distance(to_goal, valid)
    names, succ, cell = _single_agent_moves(graph)
    k = len(names)
    s = int(start[0]) * n + int(start[1])
    combos = np.arange(k * k, dtype=np.uint8)
    spent = 0
    bound = h0
    while spent <= budget:
        parent: dict[int, tuple[int, int]] = {s: (s, 0)}
        frontier = np.array([s], dtype=np.int64)
        target, pruned, g = None, False, 0
        while frontier.size:
            f0, f1 = frontier // n, frontier % n
            hit = _within(to_goal, partner, f0, f1, 0)
            if hit.any():
                target = int(frontier[int(np.argmax(hit))])
                break
            if g == bound:
                pruned = True
                break
            m0 = succ[:, f0]  # (k, F)
            m0 = np.where(cell[m0] == cell[f1][None, :], f0[None, :], m0)  # blocked by agent 1 where it stands
            m1 = succ[:, f1]
            blocked = cell[m1][None, :, :] == cell[m0][:, None, :]  # (k0, k1, F): agent 0 where it moved to
            m1 = np.where(blocked, f1[None, None, :], m1[None, :, :])
            key = (m0[:, None, :] * n + m1).reshape(-1)
            par = np.broadcast_to(frontier, (k * k, frontier.size)).reshape(-1)
            hw = np.broadcast_to(combos[:, None], (k * k, frontier.size)).reshape(-1)
            spent += key.size
            key, first = np.unique(key, return_index=True)  # first occurrence: deterministic parent
            par, hw = par[first], hw[first]
            new = np.fromiter((int(x) not in parent for x in key), dtype=bool, count=key.size)
            key, par, hw = key[new], par[new], hw[new]
            ok = _within(to_goal, partner, key // n, key % n, bound - g - 1)
            pruned = pruned or not ok.all()
            for x, p, a in zip(key.tolist(), par.tolist(), hw.tolist(), strict=True):
                parent[x] = (p, a)
            frontier = key[ok]
            g += 1
        if target is not None:
            plan: dict[tuple[int, int], tuple[str, str]] = {}
            node = target
            while node != s:
                p, a = parent[node]
                plan[(p // n, p % n)] = (names[a // k], names[a % k])
                node = p
            return plan
        if not pruned:  # the whole reachable joint space was searched: no valid pair can be reached
            return None
        bound += 1
    return None


class PlannerBefore19(ExpertPlanner):
    """The planner before issue 19: the whole cost table per goal pair, no first-move cache, the old search."""

    shares = False  # nor did it share answers with the other planners on its graph

    def _best_pair(self, nodes: Sequence[int]) -> tuple[int, int] | None:
        if self.goals.size == 0:
            return None
        cost = self.pair_costs(nodes)
        flat = int(np.argmin(cost))
        if cost.flat[flat] == np.iinfo(np.int64).max:
            return None
        i, j = divmod(flat, cost.shape[1])
        return int(self.goals[i]), int(self.goals[j])

    def _first_move_clear(self, node: int, target: int, occupied: Cell | None) -> tuple[str, bool]:
        return self._first_move_search(node, target, occupied)

    def _joint_search(self, nodes: Sequence[int]) -> dict[tuple[int, int], tuple[str, str]] | None:
        if self._partner is None:
            self._partner = partner_distance(self.to_each_goal(), self.valid)
        return joint_plan_bounded(self.graph, self.goals, self.valid, nodes, self.to_each_goal(), partner=self._partner)
