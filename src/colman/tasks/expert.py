"""The shortest-path expert: both agents walk shortest pose-graph paths to the best valid goal pose pair, then Pickup.

Rules (docs/task.md; Cordial Sync's ``FurnLiftNApartStateEpisode.next_expert_action`` read as facts):

- when the pickup conditions hold now (TV visible to both, agents far enough apart), both agents Pickup;
- otherwise a goal pose pair is chosen: goal poses are the poses from which the TV is visible, a pair is valid
  when its cells are at least ``min_pickup_distance`` grid steps apart. colman picks the ordered pair with the
  fewest joint steps, max(d0, d1), breaking ties by d0 + d1 and then by pose order (deterministic). Cordial Sync
  minimised d0 + d1 alone; minimising the larger of the two is what makes the expert's episodes as short as
  possible (a walk along such paths can never pass through an earlier valid pair, so the expert lifts exactly
  on arrival: joint steps = min over pairs of max(d0, d1), plus the Pickup step);
- each agent takes the first action of a shortest path to its goal pose, or Pass once there;
- a pair both agents stand on whose conditions fail in the simulator (for instance one agent's body hides the
  TV from the other) is dropped and the agents re-plan, as in Cordial Sync's expert.

Agents block each other in the simulator, and the pose graph ignores the other agent (as Cordial Sync's expert
does). colman adds two things: among the shortest-path first moves it prefers one that does not walk into the other
agent (agent 0 against agent 1's cell, agent 1 against agent 0's cell after agent 0's move, as the simulator runs
them in that order); and when every shortest move of an agent is blocked, it searches the two agents' joint poses
(:mod:`colman.tasks.joint_plan`) for the fewest joint steps to a valid pair under the blocking rule and follows
that joint plan. Where that search is too large, it takes a shortest detour around the other agent's cell, or
waits (Pass) when there is none.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from colman.tasks.joint_plan import BoundTables, joint_plan_bounded, partner_distance
from colman.tasks.posegraph import UNREACHABLE, Cell, PoseGraph, step_cell
from colman.tasks.rules import PASS, PICKUP

_BIG = np.int64(1 << 20)
_HUGE = np.iinfo(np.int64).max


def nearest_partner(d1: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Per goal i of agent 0: agent 1's steps to the nearest goal j that makes (i, j) a valid pair (UNREACHABLE
    where none is reachable). d1: agent 1's steps to each goal."""
    if valid.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    return np.where(valid, d1[None, :], np.int64(UNREACHABLE)).min(axis=1)


def best_goal_pair(
    d0: np.ndarray, d1: np.ndarray, valid: np.ndarray, near1: np.ndarray | None = None
) -> tuple[int, int] | None:
    """The goal index pair (i, j) minimising (max(d0[i], d1[j]), d0[i] + d1[j], i, j) over the valid pairs both
    agents reach: the first minimum of :meth:`ExpertPlanner.pair_costs` (None: no such pair).

    Found without the whole cost table: the fewest joint steps is m = min over i of max(d0[i], near1[i]) (near1:
    :func:`nearest_partner`, which an expert keeps per agent-1 node); the valid pairs of a row with
    max(d0[i], near1[i]) = m and a column with d1[j] <= m take exactly m joint steps, and no other pair does, so
    the ties are broken on those few rows alone, in the same row-major order as the whole table's argmin.
    """
    if d0.size == 0:
        return None
    if near1 is None:
        near1 = nearest_partner(d1, valid)
    steps = np.maximum(d0, near1)
    best = steps.min()
    if best >= UNREACHABLE:
        return None
    rows = np.flatnonzero(steps == best)
    sums = np.where(valid[rows] & (d1 <= best), d0[rows][:, None] + d1, _HUGE)
    i, j = divmod(int(np.argmin(sums)), d1.size)
    return int(rows[i]), j


#: Entries a scene's shared table keeps before it starts afresh: they are answers of pure functions, so clearing
#: changes nothing the expert does, and the cap bounds the memory of a long training run (a few MB per table;
#: the distance maps, whole-graph rows, keep fewer).
SHARED_CAP = 20_000
SHARED_ROWS_CAP = 256
_SHARES_PER_GRAPH = 4  # goal sets whose shared tables a graph keeps (a static scene has one)


class _SceneShare:
    """What the experts of one pose graph and goal set share from episode to episode (a static scene keeps its
    graph, and so its goal poses, across episodes): answers that depend on the graph and the goals alone, and
    those that also depend on the pair table, which an expert uses only while its table is the goals' own (until
    it drops a pair). Nothing history-dependent is shared (the per-state action memo, walked paths, joint plans
    stay per episode), so an episode gets the actions it would get in a fresh process."""

    def __init__(self, graph: PoseGraph, goals: np.ndarray, min_distance: int) -> None:
        cells = np.asarray([graph.cell_of(int(g)) for g in goals], dtype=np.int64).reshape(-1, 2)
        manhattan = np.abs(cells[:, None, :] - cells[None, :, :]).sum(axis=2)
        self.valid = manhattan >= min_distance  # the goals' own pair table (experts take copies)
        self.valid.setflags(write=False)
        self.columns: dict[int, np.ndarray] = {}  # node -> steps from it to each goal (at most one per node)
        self.to: dict[tuple[int, Cell | None], np.ndarray] = {}  # (target, blocked cell) -> steps to target
        self.short: dict[tuple[int, int], tuple[tuple[str, Cell | None], ...]] = {}  # shortest first moves
        self.moves: dict[tuple[int, int, Cell | None], tuple[str, bool]] = {}  # _first_move_clear's answers
        # with the goals' own pair table:
        self.pairs: dict[tuple[int, int], tuple[int, int] | None] = {}  # (node0, node1) -> best pair
        self.near: dict[int, np.ndarray] = {}  # agent 1's node -> nearest_partner of its goal distances
        self.partner: np.ndarray | None = None
        self.tables: BoundTables | None = None

    @staticmethod
    def of(graph: PoseGraph, goals: np.ndarray, min_distance: int, actions: tuple[str, ...]) -> _SceneShare:
        shares: dict[tuple, _SceneShare] = graph.__dict__.setdefault("_expert_shares", {})
        key = (tuple(goals.tolist()), int(min_distance), actions)
        share = shares.get(key)
        if share is None:
            while len(shares) >= _SHARES_PER_GRAPH:
                del shares[next(iter(shares))]
            share = shares[key] = _SceneShare(graph, goals, min_distance)
        return share


def _put(table: dict, key: object, value: object, rows: bool = False) -> None:
    if len(table) >= (SHARED_ROWS_CAP if rows else SHARED_CAP):
        table.clear()
    table[key] = value


class ExpertPlanner:
    """Expert actions for one episode of two agents (graph, goal poses and caches live as long as the episode;
    the caches of pure answers are shared with the other episodes on the same graph and goals)."""

    #: Whether it shares those answers (a baseline timed against it on the same graph sets False, so that neither
    #: reuses the other's work).
    shares = True

    def __init__(self, graph: PoseGraph, goal_nodes: Sequence[int], min_distance: int, actions: Sequence[str]) -> None:
        self.graph = graph
        self.actions = tuple(actions)
        self.goals = np.asarray(sorted(set(int(g) for g in goal_nodes)), dtype=np.int64)
        share = self._share = (
            _SceneShare.of(graph, self.goals, min_distance, self.actions)
            if self.shares
            else _SceneShare(graph, self.goals, min_distance)
        )
        self.valid = share.valid.copy()  # valid[i, j]: (goal i for agent 0, goal j for agent 1)
        self._pristine = True  # valid is still the goals' own table (no pair dropped): share pair answers
        self._goal_pos = {int(g): i for i, g in enumerate(self.goals)}
        self._from: dict[int, np.ndarray] = {}  # node -> steps to each goal
        self._to = share.to  # (target, blocked cell) -> steps to target
        self._pairs = share.pairs  # (node0, node1) -> best pair
        self._plan: dict[tuple[int, int], tuple[str, str]] | None = None  # joint plan while agents obstruct
        self._safe: dict[tuple[int, int], tuple[int, int]] = {}  # joint state -> pair it reaches unobstructed
        self._memo: dict[tuple[int, int], tuple[str, str]] = {}  # joint state -> the action given there
        self._near = share.near  # agent 1's node -> nearest_partner of its goal distances
        self._moves = share.moves  # _first_move_clear's answers
        self._each: np.ndarray | None = None  # (goals, nodes) steps from every node to each goal, on first use
        self._partner = share.partner  # (goals, nodes) steps to goal i's nearest valid partner, on first use
        self._tables = share.tables  # the joint search's bound tests, made with _partner

    def to_each_goal(self) -> np.ndarray:
        """(goals, nodes) steps from every node to each goal pose: one batched search per episode (or per scene)."""
        if self._each is None:
            self._each = self.graph.distances_to_each(self.goals)
        return self._each

    # ---- distances --------------------------------------------------------------------------------
    def to_goals(self, node: int) -> np.ndarray:
        """Steps from ``node`` to each goal pose (UNREACHABLE where none)."""
        got = self._from.get(node)
        if got is None:  # a column of the goal distance maps: no search per pose
            got = self._share.columns.get(node)
            if got is None:
                got = self.to_each_goal()[:, node].astype(np.int64)
                got.setflags(write=False)  # shared with the later episodes on the graph
                self._share.columns[node] = got
            self._from[node] = got
        return got

    def _to_target(self, target: int, blocked: Cell | None = None) -> np.ndarray:
        key = (target, blocked)
        got = self._to.get(key)
        if got is None:
            i = self._goal_pos.get(target) if blocked is None else None
            if i is not None:  # a goal pose's map is a row of the batched search
                got = self.to_each_goal()[i]
            else:
                got = self.graph.distances_to([target], [blocked] if blocked is not None else [])
            _put(self._to, key, got, rows=True)
        return got

    def pair_costs(self, nodes: Sequence[int]) -> np.ndarray:
        """Joint-step cost of each ordered goal pair from ``nodes``: max(d0, d1) * BIG + d0 + d1 (invalid: huge).

        The definition of the pair the expert heads for (its first minimum, row-major); :meth:`best_pair` finds
        that minimum with :func:`best_goal_pair` without making the table."""
        d0, d1 = self.to_goals(nodes[0]), self.to_goals(nodes[1])
        ok = self.valid & (d0[:, None] < UNREACHABLE) & (d1[None, :] < UNREACHABLE)
        cost = np.maximum(d0[:, None], d1[None, :]) * _BIG + d0[:, None] + d1[None, :]
        return np.where(ok, cost, np.iinfo(np.int64).max)

    def best_pair(self, nodes: Sequence[int]) -> tuple[int, int] | None:
        """The goal pose pair (agent 0's, agent 1's) the expert heads for; None when no valid pair is reachable."""
        key = (int(nodes[0]), int(nodes[1]))
        if key in self._pairs:
            return self._pairs[key]
        found = self._best_pair(nodes)
        _put(self._pairs, key, found)
        return found

    def _best_pair(self, nodes: Sequence[int]) -> tuple[int, int] | None:
        if self.goals.size == 0:
            return None
        n1 = int(nodes[1])
        d1 = self.to_goals(n1)
        if n1 not in self._near:  # a column of the joint search's partner table, when there is one, is the same
            self._near[n1] = nearest_partner(d1, self.valid) if self._partner is None else self._partner[:, n1]
        found = best_goal_pair(self.to_goals(int(nodes[0])), d1, self.valid, self._near[n1])
        if found is None:
            return None
        return int(self.goals[found[0]]), int(self.goals[found[1]])

    def optimal_joint_steps(self, nodes: Sequence[int]) -> int | None:
        """Fewest joint steps until both agents stand on a valid goal pair (None: unreachable)."""
        pair = self.best_pair(nodes)
        if pair is None:
            return None
        return int(
            max(self.to_goals(nodes[0])[self._goal_pos[pair[0]]], self.to_goals(nodes[1])[self._goal_pos[pair[1]]])
        )

    def drop_pair(self, nodes: Sequence[int]) -> bool:
        """Mark the pair the agents stand on as failing; True if it was a valid pair."""
        i, j = self._goal_pos.get(int(nodes[0])), self._goal_pos.get(int(nodes[1]))
        if i is None or j is None or not self.valid[i, j]:
            return False
        self.valid[i, j] = False
        self._pristine = False  # from here on the pair answers are this episode's own
        self._partner = self._tables = None  # goal i's nearest valid partner may be farther now
        self._near = {}
        self._pairs = {}
        self._safe.clear()
        self._memo.clear()
        return True

    # ---- actions ----------------------------------------------------------------------------------
    def _first_move(self, node: int, target: int, occupied: Cell | None) -> str:
        """First action of a shortest path from node to target that does not walk into ``occupied``."""
        return self._first_move_clear(node, target, occupied)[0]

    def _first_move_clear(self, node: int, target: int, occupied: Cell | None) -> tuple[str, bool]:
        """(action, True when it is a shortest-path move; False: a detour around ``occupied`` or a wait)."""
        key = (node, target, occupied)
        got = self._moves.get(key)
        if got is None:  # the distance maps it reads never change on the graph
            got = self._first_move_search(node, target, occupied)
            _put(self._moves, key, got)
        return got

    def _shortest_moves(self, node: int, target: int) -> tuple[tuple[str, Cell | None], ...]:
        """The actions (in action order) that start a shortest path from node to target, each with the cell it
        moves to (None: a turn); none when the target is out of reach."""
        key = (node, target)
        got = self._share.short.get(key)
        if got is None:
            dist = self._to_target(target)
            d = dist[node]
            got = ()
            if d < UNREACHABLE:
                here, rot, succ = self.graph.cell_of(node), node % 4, self.graph.successor
                got = tuple(
                    (a, step_cell(here, rot, a))
                    for a in self.actions
                    if (nxt := succ(node, a)) is not None and dist[nxt] == d - 1
                )
            _put(self._share.short, key, got)
        return got

    def _first_move_search(self, node: int, target: int, occupied: Cell | None) -> tuple[str, bool]:
        for a, cell in self._shortest_moves(node, target):
            if occupied is None or cell != occupied:
                return a, True
        if occupied is None:
            return PASS, False
        # every shortest move walks into the other agent: a shortest path with its cell as a wall
        dist = self._to_target(target, occupied)
        if dist[node] < UNREACHABLE:
            here, rot = self.graph.cell_of(node), node % 4
            for a in self.actions:
                nxt = self.graph.successor(node, a)
                if nxt is None or dist[nxt] != dist[node] - 1:
                    continue
                if step_cell(here, rot, a) == occupied:
                    continue
                return a, False
        return PASS, False

    def _local(self, nodes: Sequence[int], pair: tuple[int, int]) -> tuple[tuple[str, str], bool]:
        """Each agent's next move towards its goal pose; False when one of them is in the other's way."""
        n0, n1 = nodes[0], nodes[1]
        cells = self.graph.cells
        c0, c1 = cells[n0 // 4], cells[n1 // 4]
        a0, ok0 = (PASS, True) if n0 == pair[0] else self._first_move_clear(n0, pair[0], c1)
        if n1 == pair[1]:
            return (a0, PASS), ok0
        moved = step_cell(c0, n0 % 4, a0)  # agent 0 has moved already when agent 1's action runs
        occupied = moved if moved is not None and moved in self.graph.index and moved != c1 else c0
        a1, ok1 = self._first_move_clear(n1, pair[1], occupied)
        return (a0, a1), ok0 and ok1

    def _next(self, state: tuple[int, int], acts: tuple[str, str]) -> tuple[int, int]:
        """The joint state after ``acts`` under the simulator's blocking rule (agent 0 moves first)."""
        succ = self.graph.successor
        n0 = succ(state[0], acts[0]) if acts[0] != PASS else state[0]
        n0 = state[0] if n0 is None or n0 // 4 == state[1] // 4 else n0
        n1 = succ(state[1], acts[1]) if acts[1] != PASS else state[1]
        n1 = state[1] if n1 is None or n1 // 4 == n0 // 4 else n1
        return n0, n1

    def _conflict_ahead(self, state: tuple[int, int], pair: tuple[int, int]) -> bool:
        """Walk both agents' paths forward: True if one will stand in the other's way before they arrive."""
        path = []
        for _ in range(self.graph.n + 1):
            if self._safe.get(state) == pair or state == pair:
                break
            acts, clear = self._local(state, pair)
            if not clear:
                return True
            path.append(state)
            state = self._next(state, acts)
        self._safe.update((s, pair) for s in path)
        return False

    def _partner_table(self) -> np.ndarray:
        """:func:`~colman.tasks.joint_plan.partner_distance` of this episode's pair table, made on first use."""
        if self._partner is None:
            self._partner = partner_distance(self.to_each_goal(), self.valid)
            if self._pristine:  # the goals' own pair table: the next episodes on this graph reuse it
                self._share.partner = self._partner
        return self._partner

    def _joint_search(self, nodes: Sequence[int]) -> dict[tuple[int, int], tuple[str, str]] | None:
        """The joint-pose search, bounded (see :func:`colman.tasks.joint_plan.joint_plan_bounded`)."""
        partner = self._partner_table()
        if self._tables is None:
            self._tables = BoundTables(self.to_each_goal(), partner)
            if self._pristine:
                self._share.tables = self._tables
        return joint_plan_bounded(
            self.graph, self.goals, self.valid, nodes, self.to_each_goal(), partner=self._partner, tables=self._tables
        )

    def actions_for(self, nodes: Sequence[int], conditions_hold: bool) -> tuple[str, str]:
        """The expert's joint action in the state where the agents stand on ``nodes``."""
        if conditions_hold:
            return PICKUP, PICKUP
        if self.drop_pair(nodes):  # standing on a valid pair without the conditions: that pair fails here
            self._plan = None
        state = (int(nodes[0]), int(nodes[1]))
        if state not in self._memo:
            self._memo[state] = self._actions(state)
        return self._memo[state]

    def _actions(self, state: tuple[int, int]) -> tuple[str, str]:
        """actions_for without the per-state cache. The action it gives in a state starts a shortest joint path from
        there (a joint plan's, or the per-agent paths' when they do not obstruct; the local rule where the bounded
        search gave up), whatever state came before, so caching it per joint state changes nothing the agents do.
        The cache is cleared when a goal pair is dropped."""
        nodes = state
        if self._plan is not None:
            if state in self._plan:
                return self._plan[state]
            self._plan = None  # the agents left the joint plan (another policy acted): plan afresh
        # On a path already walked forward without obstruction the pair stays optimal: no new search needed.
        pair = self._safe.get(state) or self.best_pair(nodes)
        if pair is None:
            return PASS, PASS
        acts, clear = self._local(nodes, pair)
        if not clear or self._conflict_ahead(state, pair):
            # one agent is (or will be) in the other's way: search the joint poses for the true shortest way
            self._plan = self._joint_search(nodes)
            if self._plan is not None and state in self._plan:
                return self._plan[state]
        return acts
