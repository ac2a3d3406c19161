"""Breadth-first search over the two agents' *joint* poses, with the simulator's blocking rule.

The expert's per-agent shortest paths ignore the other agent. When one agent stands in the other's way, this
search finds the fewest joint steps to a valid goal pair under the real dynamics: agent 0's action runs first,
then agent 1's; a move into the cell the other agent occupies at that moment fails (the agent stays). The state
space is (number of poses)^2, a few million for a living room, searched level by level with numpy; the expert
only calls it when the agents are about to obstruct each other (bench/eval.py counts and times those calls).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from colman.tasks.posegraph import UNREACHABLE, PoseGraph
from colman.tasks.rules import PASS

#: The largest joint state space searched (states); beyond it the expert keeps its local rule.
MAX_STATES = 16_000_000


def _single_agent_moves(graph: PoseGraph) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """(action names with Pass first, successor table [k, n] where a blocked move stays put, cell of each pose).

    Integers of 32 bits where every joint state index ``node0 * n + node1`` fits them (halving the memory the
    searches stream through). Made once per graph and kept on it (read-only): a static scene's graph outlives its
    episodes and searches."""
    cached = graph.__dict__.get("_joint_moves")
    if cached is not None:
        return cached
    n = graph.n
    names = (PASS, *graph.actions)
    ident = np.arange(n, dtype=np.int32 if n * n < 2**31 else np.int64)  # a joint state index fits its type
    moves = [np.where(graph.succ[i, :n] == n, ident, graph.succ[i, :n]) for i in range(len(names) - 1)]
    succ, cell = np.vstack([ident, *moves]), ident // 4
    succ.setflags(write=False)
    cell.setflags(write=False)
    graph.__dict__["_joint_moves"] = (names, succ, cell)
    return names, succ, cell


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
    names, succ, cell = _single_agent_moves(graph)
    k = len(names)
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


#: Joint states the bounded search may generate (all its passes together) before it gives up.
BUDGET = 200_000


def partner_distance(to_goal: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(goals, nodes): for goal i of agent 0, the steps from each node to the nearest goal j of agent 1 that makes
    (i, j) a valid pair (UNREACHABLE where goal i has no valid partner). One pass over ``valid`` per episode; it
    turns :func:`_within`'s matrix product over goal pairs into an elementwise test."""
    far = np.full(to_goal.shape, UNREACHABLE, dtype=to_goal.dtype)
    for i in np.flatnonzero(valid.any(axis=1)):
        far[i] = to_goal[valid[i]].min(axis=0)
    return far


def _within(to_goal: np.ndarray, partner: np.ndarray, a0: np.ndarray, a1: np.ndarray, t: int) -> np.ndarray:
    """Per joint state (a0[i], a1[i]): some valid goal pair is at most ``t`` steps away for *both* agents.

    That is the lower bound h(s) = min over valid pairs of max(d0, d1) (each agent alone on the pose graph, which
    ignores blocking, so it never overestimates) compared with ``t``: with ``partner`` =
    :func:`partner_distance`, goal i of agent 0 has a valid partner within t of agent 1 exactly when
    partner[i, a1] <= t, so h(s) <= t when some i has both to_goal[i, a0] and partner[i, a1] <= t.
    """
    return (np.maximum(to_goal[:, a0], partner[:, a1]) <= t).any(axis=0)


class BoundTables:
    """:func:`_within` on tables made once per pair table (the expert keeps them; a search makes them when given
    none), with the same answers.

    Both tables are transposed to (nodes, goals) and capped to bytes, so a state's test reads two short contiguous
    rows instead of a strided column of each table; capping at 255 leaves every test with ``t < 255`` unchanged (a
    capped distance is still above t; larger t use the tables as given). The goals are padded to whole 64-bit
    words with capped columns (never within t), so "any goal within t" is an OR of a few words per state instead
    of a reduction along each short row. At distance 0 a pose is at most one goal (the goal poses are distinct),
    so :meth:`at_goal` looks that goal up instead of testing them all.
    """

    CAP = 255

    def __init__(self, to_goal: np.ndarray, partner: np.ndarray) -> None:
        self.to_goal, self.partner = to_goal, partner
        goals, n = to_goal.shape
        width = max(8, -(-goals // 8) * 8)
        self.d0 = np.full((n, width), self.CAP, dtype=np.uint8)
        self.d0[:, :goals] = np.minimum(to_goal, self.CAP).T
        self.d1 = np.full((n, width), self.CAP, dtype=np.uint8)
        self.d1[:, :goals] = np.minimum(partner, self.CAP).T
        rows, nodes = np.nonzero(to_goal == 0)
        self.goal_of = np.full(n, -1, dtype=np.int64)  # the goal a pose is (distance 0 to it), -1: none
        self.goal_of[nodes] = rows
        self.single = np.bincount(nodes, minlength=n).max(initial=0) <= 1  # else at_goal tests every goal

    def within(self, a0: np.ndarray, a1: np.ndarray, t: int) -> np.ndarray:
        if t >= self.CAP:
            return _within(self.to_goal, self.partner, a0, a1, t)
        rows0, rows1 = np.take(self.d0, a0, axis=0), np.take(self.d1, a1, axis=0)
        near = (np.maximum(rows0, rows1) <= t).view(np.uint64)  # (states, words): 8 goals a word
        out = near[:, 0].copy()
        for w in range(1, near.shape[1]):
            out |= near[:, w]
        return out != 0

    def at_goal(self, a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
        """Both agents stand on a valid goal pair (h = 0)."""
        if not self.single:
            return self.within(a0, a1, 0)
        i = self.goal_of[a0]
        hit = i >= 0
        hit[hit] = self.partner[i[hit], a1[hit]] <= 0
        return hit


def lower_bound(to_goal: np.ndarray, valid: np.ndarray, start: Sequence[int]) -> int | None:
    """min over valid pairs of max(d0, d1) from ``start`` (None: no valid pair reachable by both)."""
    d0 = to_goal[:, int(start[0])].astype(np.int64)
    d1 = to_goal[:, int(start[1])].astype(np.int64)
    cost = np.maximum(d0[:, None], d1[None, :])
    ok = valid & (d0[:, None] < UNREACHABLE) & (d1[None, :] < UNREACHABLE)
    return int(cost[ok].min()) if ok.any() else None


_VISITED = threading.local()  # per thread: (stamps buffer, the last stamp used in it), see _visited


def _visited(size: int) -> tuple[np.ndarray, int]:
    """A buffer of at least ``size`` visited stamps (bytes) and the last stamp used in it.

    One buffer per thread, reused by every search (each pass takes the next stamp): allocating the ~10 MB of a
    living room's joint states anew (most of them never touched) and faulting the touched pages in cost a short
    search more than the search itself. When the stamps run out the search takes a fresh zeroed buffer, so a stale
    stamp never reads as seen, and the pages the old one had touched go back."""
    buf, stamp = getattr(_VISITED, "state", (None, 0))
    if buf is None or buf.size < size:
        buf, stamp = np.zeros(size, dtype=np.uint8), 0
    return buf, stamp


def _first_of_each(key: np.ndarray, fresh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the distinct values of key[fresh], sorted; the position in ``key`` of each one's first occurrence).

    The same as ``np.unique(key, return_index=True)`` restricted to the unvisited positions ``fresh`` (ascending):
    a state is visited or not as a whole, so every copy of it stays or goes together and the first occurrence of a
    new state is the one the unrestricted call would keep (the smallest joint action, then the earliest frontier
    state). One plain sort of ``key * 2**bits + position`` (distinct values, so no stable sort is needed) instead
    of np.unique's stable argsort.
    """
    bits = max(int(key.size - 1).bit_length(), 1)  # (key << bits) | position: shifts, not divisions
    c = np.take(key, fresh).astype(np.int64)
    c <<= bits
    c |= fresh
    c.sort()
    values = c >> bits
    keep = np.empty(c.size, dtype=bool)
    keep[:1] = True
    np.not_equal(values[1:], values[:-1], out=keep[1:])
    keep = np.flatnonzero(keep)  # then np.take: several times faster than a boolean mask on these arrays
    return np.take(values, keep).astype(key.dtype), np.take(c, keep) & ((1 << bits) - 1)


def joint_plan_bounded(
    graph: PoseGraph,
    goals: np.ndarray,
    valid: np.ndarray,
    start: Sequence[int],
    to_goal: np.ndarray,
    budget: int = BUDGET,
    partner: np.ndarray | None = None,
    tables: BoundTables | None = None,
) -> dict[tuple[int, int], tuple[str, str]] | None:
    """The same shortest joint path as :func:`joint_plan`, searching only joint states that can still make it.

    to_goal: ``graph.distances_to_each(goals)``; partner: ``partner_distance(to_goal, valid)``; tables:
    ``BoundTables(to_goal, partner)`` (each made here when not given; the expert keeps them per episode).
    Iterative deepening on the joint-step bound B, from the per-agent lower bound h(start) up: a pass is the
    breadth-first search of :func:`joint_plan` that drops every state s reached after g steps with g + h(s) > B.
    h never overestimates, so no state of a path of length <= B is dropped and the first pass that reaches a valid
    pair finds a shortest joint path (the same length as the full search; among equally short paths it may pick
    another). Obstructions cost the agents a step or two over h, so a pass or two over a few hundred states
    replaces a search of ~10^6; where the agents would need a long detour the passes grow, and past ``budget``
    generated states the search gives up (None) and the expert keeps its local rule, so no call costs more than a
    bounded amount.

    Which of several equally short paths it returns is part of its contract (the golden test holds it): at each
    level a new state's parent is its first occurrence in (joint action, frontier position) order, the frontier
    sorted by state, and the target the first frontier state on a valid pair.
    """
    n = graph.n
    h0 = lower_bound(to_goal, valid, start) if goals.size else None
    if h0 is None:
        return None
    if tables is None:
        tables = BoundTables(to_goal, partner_distance(to_goal, valid) if partner is None else partner)
    names, succ, _ = _single_agent_moves(graph)
    k = len(names)
    # A joint state is (node0 << shift) | node1: ordered as node0 * n + node1 is (node0 first, then node1), so
    # every sorted frontier and first occurrence is the same, and it splits with a shift and a mask, not a division.
    shift = max(int(n - 1).bit_length(), 1)
    low = (1 << shift) - 1
    if n << shift >= 2**31:
        succ = succ.astype(np.int64)
    s = (int(start[0]) << shift) | int(start[1])
    # Visited joint states: seen[x] == stamp (one stamp per pass, so a pass starts with an empty set at no cost)
    buf, stamp = _visited(n << shift)
    seen = buf[: n << shift]
    try:
        spent = 0
        bound = h0
        while spent <= budget:
            if stamp == np.iinfo(np.uint8).max:
                buf, stamp = np.zeros(buf.size, dtype=np.uint8), 0
                seen = buf[: n << shift]
            stamp += 1
            seen[s] = stamp
            # per level: (its new states sorted, each one's parent, each one's joint action index)
            levels: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
            frontier = np.array([s], dtype=succ.dtype)
            target, pruned, g = None, False, 0
            while frontier.size:
                f0, f1 = frontier >> shift, frontier & low
                hit = tables.at_goal(f0, f1)
                if hit.any():
                    target = int(frontier[int(np.argmax(hit))])
                    break
                if g == bound:
                    pruned = True
                    break
                # a pose's cell is pose >> 2 (four rotations per cell): a shift, cheaper than a lookup in ``cell``
                m0 = np.take(succ, f0, axis=1)  # (k, F)
                m0 = np.where((m0 >> 2) == (f1 >> 2)[None, :], f0[None, :], m0)  # blocked by agent 1 where it stands
                m1 = np.take(succ, f1, axis=1)
                blocked = (m1 >> 2)[None, :, :] == (m0 >> 2)[:, None, :]  # (k0, k1, F): agent 0 where it moved to
                m1 = np.where(blocked, f1[None, None, :], m1[None, :, :])
                key = ((m0 << shift)[:, None, :] | m1).reshape(-1)  # flat index (a0 * k + a1) * F + frontier position
                spent += key.size
                key, first = _first_of_each(key, np.flatnonzero(np.take(seen, key) != stamp))  # deterministic parent
                seen[key] = stamp
                levels.append((key, frontier[first % frontier.size], (first // frontier.size).astype(np.uint8)))
                ok = tables.within(key >> shift, key & low, bound - g - 1)
                pruned = pruned or not ok.all()
                frontier = np.take(key, np.flatnonzero(ok))
                g += 1
            if target is not None:
                plan: dict[tuple[int, int], tuple[str, str]] = {}
                node = target
                for keys, parents, hows in reversed(levels[:g]):  # the target is among level g - 1's new states
                    j = int(np.searchsorted(keys, node))
                    p, a = int(parents[j]), int(hows[j])
                    plan[(p >> shift, p & low)] = (names[a // k], names[a % k])
                    node = p
                return plan
            if not pruned:  # the whole reachable joint space was searched: no valid pair can be reached
                return None
            bound += 1
        return None
    finally:
        _VISITED.state = (buf, stamp)
