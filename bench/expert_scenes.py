"""The expert's per-episode and per-scene work, each against its baseline in the same run.

- expert_scenes.call_us: the expert's planning (``ExpertPlanner.actions_for`` and the goal pair the task checks)
  over many DAgger-like episodes back to back in two static scenes, the batched trainer's bench set-up, against a
  planner that shares nothing across episodes (``shares = False``: every cache per episode), on the
  same states;
- expert_scenes.goal_distances_ms: ``PoseGraph.distances_to_each`` on dynamic episodes' graphs and goal poses
  against the search that unpacked every level's new bits (kept below as the baseline);
- expert_scenes.graph_build_ms: building a dynamic episode's pose graph (all its tables) against the edge-by-edge
  loop that made its successor table alone.

``COLMAN_BENCH_SCENE_STEPS`` joint steps (default 3,000) and ``COLMAN_BENCH_DYNAMIC_EPISODES`` (default 12).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402
from colman.config import SimConfig, TaskConfig  # noqa: E402
from colman.tasks.env import AGENTS, FurnLiftEnv  # noqa: E402
from colman.tasks.expert import ExpertPlanner  # noqa: E402
from colman.tasks.posegraph import UNREACHABLE, PoseGraph  # noqa: E402
from colman.testing import successors_edge_by_edge  # noqa: E402


class _PerEpisode(ExpertPlanner):
    shares = False  # every answer made afresh each episode


def distances_unpacking_each_level(graph: PoseGraph, targets: Sequence[int]) -> np.ndarray:
    """distances_to_each by unpacking each level: its frontier rows unpacked to (rows, targets) bits and put in place."""
    key = tuple(int(t) for t in targets)
    g, n = len(key), graph.n
    dist = np.full((g, n), UNREACHABLE, dtype=np.int32)
    words = (g + 63) // 64
    bits = np.zeros((g, 8 * words), dtype=np.uint8)
    bits[:, : (g + 7) // 8] = np.packbits(np.eye(g, dtype=bool), axis=1)
    frontier = np.zeros((n + 1, words), dtype=np.uint64)
    np.bitwise_or.at(frontier, np.asarray(key), bits.view(np.uint64))
    seen = frontier[:n].copy()
    nxt, more = np.empty_like(seen), np.empty_like(seen)
    flat = dist.reshape(-1)
    rows = np.flatnonzero(frontier[:n].any(axis=1))
    d = 0
    while rows.size:
        hit = np.unpackbits(np.take(frontier, rows, axis=0).view(np.uint8), axis=1, count=g)
        r, k = np.nonzero(hit)
        np.put(flat, k * n + np.take(rows, r), d)
        d += 1
        np.take(frontier, graph.succ[0, :n], axis=0, out=nxt)
        for ai in range(1, len(graph.actions)):
            nxt |= np.take(frontier, graph.succ[ai, :n], axis=0, out=more)
        nxt &= ~seen
        seen |= nxt
        frontier[:n] = nxt
        rows = np.flatnonzero(nxt.any(axis=1))
    return dist


def scenes_calls(steps: int, seed: int = 0) -> tuple[float, float, int, int]:
    """(seconds per call shared, per episode, calls, episodes) along DAgger-like episodes in two static scenes."""
    task_cfg = TaskConfig(scenes="FloorPlan201,FloorPlan202", scene_type="static", max_agent_steps=200)
    env = FurnLiftEnv(SimConfig(), task_cfg, seed=seed, frames=False)
    rng = np.random.default_rng(seed)
    spent = {"shared": 0.0, "episode": 0.0}
    calls = episodes = mismatches = 0
    try:
        planners: dict[str, ExpertPlanner] = {}
        for _ in range(steps):
            if not env.agents:
                env.reset()
                ex, md = env.task.expert, env.task.task.min_pickup_distance
                planners = {w: cls(ex.graph, ex.goals.tolist(), md, ex.actions)
                            for w, cls in (("shared", ExpertPlanner), ("episode", _PerEpisode))}  # fmt: skip
                episodes += 1
            nodes = [env.task.agent_node(i) for i in range(2)]
            hold = env.task.conditions().hold
            acts = {}
            for w in ("episode", "shared") if calls % 2 else ("shared", "episode"):  # alternate who goes first
                t0 = time.perf_counter()
                acts[w] = planners[w].actions_for(nodes, hold)
                planners[w].best_pair(nodes)
                spent[w] += time.perf_counter() - t0
            mismatches += acts["shared"] != acts["episode"]
            calls += 1
            names = env.action_names
            if rng.random() < 0.5:
                act = {a: int(rng.integers(len(names))) for a in AGENTS}
            else:
                act = {a: names.index(x) for a, x in zip(AGENTS, acts["shared"], strict=True)}
            env.step(act)
    finally:
        env.close()
    if mismatches:
        raise SystemExit(f"the shared and per-episode planners disagreed on {mismatches} states")
    return spent["shared"] / calls, spent["episode"] / calls, calls, episodes


def dynamic_tables(episodes: int) -> tuple[float, float, float, float]:
    """(goal distances ms new, before; graph build ms new, edge loop) per dynamic living-room episode."""
    env = FurnLiftEnv(SimConfig(), TaskConfig(scenes="FloorPlan201,FloorPlan203,FloorPlan205"), seed=1, frames=False)
    t = dict.fromkeys(("each", "each_old", "graph", "graph_old"), 0.0)
    try:
        for _ in range(episodes):
            env.reset()
            g, goals = env.task.graph, env.task.expert.goals
            t0 = time.perf_counter()
            fresh = PoseGraph(g.cells, g.actions)
            t1 = time.perf_counter()
            successors_edge_by_edge(fresh)
            t2 = time.perf_counter()
            new = fresh.distances_to_each(goals)
            t3 = time.perf_counter()
            old = distances_unpacking_each_level(fresh, goals)
            t4 = time.perf_counter()
            if not np.array_equal(new, old):
                raise SystemExit("distances_to_each differs from the search it replaced")
            t["graph"] += t1 - t0
            t["graph_old"] += t2 - t1
            t["each"] += t3 - t2
            t["each_old"] += t4 - t3
    finally:
        env.close()
    return tuple(1e3 * t[k] / episodes for k in ("each", "each_old", "graph", "graph_old"))  # type: ignore[return-value]


def main() -> None:
    b = Bench("expert_scenes")
    shared, per_episode, calls, episodes = scenes_calls(int(os.environ.get("COLMAN_BENCH_SCENE_STEPS", "3000")))
    b.compare("call_us", 1e6 * shared, 1e6 * per_episode, "us")
    b.report("calls", calls, "calls")
    b.report("episodes", episodes, "episodes")
    each, each_old, graph, graph_old = dynamic_tables(int(os.environ.get("COLMAN_BENCH_DYNAMIC_EPISODES", "12")))
    b.compare("goal_distances_ms", each, each_old, "ms")
    b.compare("graph_build_ms", graph, graph_old, "ms")
    b.save()


if __name__ == "__main__":
    main()
