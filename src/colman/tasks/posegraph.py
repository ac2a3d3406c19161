"""The pose graph of one episode: nodes (grid cell, rotation), edges the navigation actions.

A node is ``cell_index * 4 + rotation_index`` for rotations 0, 90, 180, 270 degrees (AI2-THOR yaw: 0 faces +z,
90 faces +x). Edges: MoveAhead (and, with the paper's action set, MoveLeft / MoveRight) to the neighbouring
reachable cell, RotateLeft / RotateRight to the neighbouring rotation, *including* 270 -> 0 and 0 -> 270 (Cordial
Sync's graph tested ``abs(a - b) % 360 == 90`` and so missed that edge, making their expert turn three times
where once would do). Shortest paths are breadth-first searches on numpy arrays: one search touches each node
once, about a millisecond for a living room's ~1,500 poses.

The graph is built from the reachable cells alone: the other agent is not an obstacle here (the expert steers
around it separately, see :mod:`colman.tasks.expert`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

ROTATIONS = (0, 90, 180, 270)
#: Grid direction (dx, dz) an agent faces at each rotation index.
_DIRS = ((0, 1), (1, 0), (0, -1), (-1, 0))
UNREACHABLE = np.iinfo(np.int32).max
Cell = tuple[int, int]


def rotation_index(degrees: float) -> int:
    """0..3 for a yaw of 0 / 90 / 180 / 270 degrees (rounded to the nearest quarter turn)."""
    return int(round(float(degrees) / 90.0)) % 4


#: Quarter turns from the facing direction to each move's direction.
_MOVE_OFFSET = {"MoveAhead": 0, "MoveRight": 1, "MoveBack": 2, "MoveLeft": 3}


def step_cell(cell: Cell, rot: int, action: str) -> Cell | None:
    """The cell an agent at ``cell`` facing rotation index ``rot`` moves to with ``action`` (None: not a move)."""
    offset = _MOVE_OFFSET.get(action)
    if offset is None:
        return None
    dx, dz = _DIRS[(rot + offset) % 4]
    return (cell[0] + dx, cell[1] + dz)


def step_rotation(rot: int, action: str) -> int:
    if action == "RotateRight":
        return (rot + 1) % 4
    if action == "RotateLeft":
        return (rot - 1) % 4
    return rot


class PoseGraph:
    """Directed graph over (cell, rotation) for the given navigation actions."""

    def __init__(self, cells: Iterable[Cell], actions: Sequence[str]) -> None:
        self.cells: list[Cell] = sorted({(int(x), int(z)) for x, z in cells})
        self.index: dict[Cell, int] = {c: i for i, c in enumerate(self.cells)}
        self.actions: tuple[str, ...] = tuple(
            a for a in actions if a in ("MoveAhead", "MoveLeft", "MoveRight", "MoveBack", "RotateLeft", "RotateRight")
        )
        self._action_row = {a: i for i, a in enumerate(self.actions)}  # action -> its row of succ / pred
        self.n = 4 * len(self.cells)
        sink = self.n  # unreachable successors point at a sink node with a self loop
        succ = np.full((len(self.actions), self.n + 1), sink, dtype=np.int32)
        count = len(self.cells)
        if count:  # whole columns at once: cell indices on a padded grid, -1 off the reachable cells
            xz = np.asarray(self.cells, dtype=np.int64)
            x, z = (xz - xz.min(axis=0) + 1).T
            grid = np.full((int(x.max()) + 2, int(z.max()) + 2), -1, dtype=np.int64)
            grid[x, z] = np.arange(count)
            base = np.arange(count, dtype=np.int64) * 4
            for ai, a in enumerate(self.actions):
                for r in range(4):
                    offset = _MOVE_OFFSET.get(a)
                    if offset is None:  # a turn: same cell, next rotation
                        succ[ai, base + r] = base + step_rotation(r, a)
                        continue
                    dx, dz = _DIRS[(r + offset) % 4]
                    dest = grid[x + dx, z + dz]
                    ok = dest >= 0
                    succ[ai, base[ok] + r] = dest[ok] * 4 + r
        self.succ = succ
        pred = np.full_like(succ, sink)
        for ai in range(len(self.actions)):
            src = np.nonzero(succ[ai, : self.n] != sink)[0]
            pred[ai, succ[ai, src]] = src  # each edge kind has at most one predecessor per node
        self.pred = pred
        # successor() reads Python lists: indexing a numpy array and converting its scalar costs more than the
        # lookup itself, and the expert asks hundreds of thousands of times per training minute
        self._succ_of: dict[str, list[int | None]] = {
            a: [None if s == sink else s for s in succ[ai].tolist()] for a, ai in self._action_row.items()
        }

    # ---- nodes ------------------------------------------------------------------------------------
    def node(self, cell: Cell, rot: int) -> int:
        return self.index[(int(cell[0]), int(cell[1]))] * 4 + rot

    def has_cell(self, cell: Cell) -> bool:
        return (int(cell[0]), int(cell[1])) in self.index

    def cell_of(self, node: int) -> Cell:
        return self.cells[node // 4]

    def successor(self, node: int, action: str) -> int | None:
        """The node ``action`` leads to from ``node`` (None when the action is not a graph edge or is blocked)."""
        row = self._succ_of.get(action)
        return None if row is None else row[node]

    # ---- searches ---------------------------------------------------------------------------------
    def _bfs(self, adj: np.ndarray, sources: Sequence[int], blocked_cells: Sequence[Cell] = ()) -> np.ndarray:
        dist = np.full(self.n + 1, UNREACHABLE, dtype=np.int32)
        dist[self.n] = -1  # the sink is never expanded
        for c in blocked_cells:
            if self.has_cell(c):
                base = self.index[(int(c[0]), int(c[1]))] * 4
                dist[base : base + 4] = -1
        frontier = np.unique(np.asarray(sources, dtype=np.int32))
        frontier = frontier[dist[frontier] == UNREACHABLE]
        dist[frontier] = 0
        d = 0
        while frontier.size:
            d += 1
            nxt = np.unique(adj[:, frontier].ravel())
            nxt = nxt[dist[nxt] == UNREACHABLE]
            dist[nxt] = d
            frontier = nxt
        out = dist[: self.n].copy()
        out[out < 0] = UNREACHABLE
        return out

    def distances_from(self, node: int) -> np.ndarray:
        """Steps from ``node`` to every node (UNREACHABLE where there is no path)."""
        return self._bfs(self.succ, [node])

    def distances_to(self, targets: Sequence[int], blocked_cells: Sequence[Cell] = ()) -> np.ndarray:
        """Steps from every node to the nearest of ``targets``, optionally treating some cells as walls."""
        return self._bfs(self.pred, targets, blocked_cells)

    def distances_to_each(self, targets: Sequence[int]) -> np.ndarray:
        """(len(targets), n) steps from every node to each target: one breadth-first search for all targets at once.

        The searches run together on bit sets (one bit per target, packed in 64-bit words): a level ORs the
        successors' bits, so the cost is that of one search on rows of ``len(targets) / 64`` words instead of
        ``len(targets)`` searches (the expert needs every goal pose's distance map for its joint-pose search).
        The bits new at level d are ORed into the bit planes of d (bit p of d set: plane p), so a level costs a
        few row operations whatever the number of targets, and the planes are unpacked into distances once at
        the end (bench/expert_scenes.py's ``goal_distances_ms`` times it against unpacking each level's new bits).
        Cached per target set: a static scene's graph outlives its episodes.
        """
        key = tuple(int(t) for t in targets)
        cache: dict[tuple[int, ...], np.ndarray] = self.__dict__.setdefault("_to_each", {})
        if key in cache:
            return cache[key]
        g = len(key)
        dist = np.full((g, self.n), UNREACHABLE, dtype=np.int32)
        if g:
            words = (g + 63) // 64  # bit rows padded to whole 64-bit words
            bits = np.zeros((g, 8 * words), dtype=np.uint8)
            bits[:, : (g + 7) // 8] = np.packbits(np.eye(g, dtype=bool), axis=1)  # target k's own bit
            frontier = np.zeros((self.n + 1, words), dtype=np.uint64)  # row n: the sink, never set
            np.bitwise_or.at(frontier, np.asarray(key), bits.view(np.uint64))
            seen = frontier[: self.n].copy()
            nxt, more = np.empty_like(seen), np.empty_like(seen)
            planes: list[np.ndarray] = []  # planes[p]: the bits whose level has bit p set (level 0: in none)
            d = 0
            while True:
                d += 1
                # a node is one step from the targets its successors reach (np.take: the row gathers, fast)
                np.take(frontier, self.succ[0, : self.n], axis=0, out=nxt)
                for ai in range(1, len(self.actions)):
                    nxt |= np.take(frontier, self.succ[ai, : self.n], axis=0, out=more)
                nxt &= ~seen
                if not nxt.any():
                    break
                seen |= nxt
                frontier[: self.n] = nxt
                for p in range(d.bit_length()):
                    if d >> p & 1:
                        if p == len(planes):  # d = 2**p: the first level with this bit
                            planes.append(np.zeros_like(seen))
                        planes[p] |= nxt
            level = np.zeros((self.n, g), dtype=np.int32)  # (node v, target k)
            for p, plane in enumerate(planes):
                level |= np.unpackbits(plane.view(np.uint8), axis=1, count=g).astype(np.int32) << p
            reached = np.unpackbits(seen.view(np.uint8), axis=1, count=g).astype(bool)
            dist = np.ascontiguousarray(np.where(reached, level, dist.dtype.type(UNREACHABLE)).T)
        dist.setflags(write=False)
        cache[key] = dist
        return dist
