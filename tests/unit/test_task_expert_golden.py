"""The expert against a golden file written by the planner before its speed-up: the same actions, plans,
goal pairs and TV visibility on training-like trajectories, bit for bit.

The trajectories are DAgger-like: each joint step the agents take a random joint action with probability ``p``,
repeat the last one with probability ``sticky`` (so they bump into walls and each other), else the expert's. Along
them the test checks every expert action, every joint plan the expert makes (which of several equally short
paths, as well as its length), both agents' TV visibility, and the expert's goal pair and bounded joint search
from extra start states next to each other by the goals (where the searches are long and ties are common).

The golden file was written with the code before the change (commit b11186c) by running this file:
``PYTHONPATH=src python tests/unit/test_task_expert_golden.py --write``. Rewriting it with newer code makes the
test vacuous: rewrite it only when the expert's behaviour is meant to change, and say so in the commit.
"""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from colman.config import SimConfig, TaskConfig
from colman.tasks.env import FurnLiftEnv
from colman.tasks.joint_plan import joint_plan_bounded, partner_distance
from colman.tasks.rules import PASS
from colman.testing import near_starts

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "expert_golden.json.gz"
#: (action set, episode seed, p random, p repeat, joint steps)
TRAJECTORIES = [
    *[("code", seed, p, sticky, 150) for seed, (p, sticky) in enumerate([(0.5, 0.3), (0.8, 0.1), (0.3, 0.5)] * 8)],
    *[("paper", 100 + seed, p, sticky, 120) for seed, (p, sticky) in enumerate([(0.5, 0.3), (0.3, 0.5)] * 4)],
]
SEARCHES_PER_EPISODE = 12
PAIRS_PER_EPISODE = 40


def _plan_rows(plan: dict[tuple[int, int], tuple[str, str]] | None, names: tuple[str, ...]) -> list[list[int]] | None:
    if plan is None:
        return None
    return sorted([s[0], s[1], names.index(a[0]), names.index(a[1])] for s, a in plan.items())


def run_trajectory(action_set: str, seed: int, p: float, sticky: float, steps: int) -> dict[str, Any]:
    """Everything the expert says along one trajectory, and its searches and pairs from extra states."""
    env = FurnLiftEnv(SimConfig(), TaskConfig(action_set=action_set), frames=False)
    try:
        env.reset(seed=seed)
        task = env.task
        ex = task.expert
        names = (PASS, *ex.graph.actions)
        rng = np.random.default_rng(seed)
        # extra states first, on a copy of the episode's fresh pair table (the expert's own stays untouched)
        valid, each = ex.valid.copy(), ex.to_each_goal()
        partner = partner_distance(each, valid)
        searches = []
        for k, start in enumerate(near_starts(ex, rng, SEARCHES_PER_EPISODE)):
            budget = 200_000 if k % 4 else 1_000
            plan = joint_plan_bounded(ex.graph, ex.goals, valid, start, each, budget=budget, partner=partner)
            searches.append({"start": start, "budget": budget, "plan": _plan_rows(plan, names)})
        pairs = []
        for _ in range(PAIRS_PER_EPISODE):
            nodes = [int(x) for x in rng.integers(ex.graph.n, size=2)]
            pairs.append({"nodes": nodes, "pair": ex.best_pair(nodes)})
        ex._pairs.clear()  # the trajectory's expert starts as it would have
        rows, plans, last, plan = [], {}, None, ex._plan
        for t in range(steps):
            if not env.agents:
                break
            expert = env.expert_actions()
            vis = [bool(task.tv_visible(i)) for i in range(2)]
            nodes = [task.agent_node(i) for i in range(2)]
            if ex._plan is not plan:  # a new joint plan (or none) was made at this step
                plan = ex._plan
                plans[str(t)] = _plan_rows(plan, names)
            acts = None if expert is None else [expert["agent_0"], expert["agent_1"]]
            rows.append([*nodes, *vis, acts])
            u, rand = rng.random(), [int(x) for x in rng.integers(len(env.action_names), size=2)]
            if last is not None and u < sticky:
                act = last
            elif expert is None or u < sticky + p:
                act = rand
            else:
                act = acts
            last = act
            env.step({"agent_0": act[0], "agent_1": act[1]})
        return {"steps": rows, "plans": plans, "searches": searches, "pairs": pairs}
    finally:
        env.close()


def _as_json(x: Any) -> Any:
    return json.loads(json.dumps(x))


def test_expert_reproduces_the_golden_trajectories_plans_and_pairs() -> None:
    golden = json.loads(gzip.decompress(GOLDEN.read_bytes()))
    assert [tuple(t["args"]) for t in golden["trajectories"]] == [tuple(a) for a in TRAJECTORIES]
    plans = searches = found = 0
    for want in golden["trajectories"]:
        got = _as_json(run_trajectory(*want["args"]))
        args = want["args"]
        for t, (g, w) in enumerate(zip(got["steps"], want["steps"], strict=True)):
            assert g == w, f"{args} step {t}: got {g}, golden {w}"
        assert got["plans"] == want["plans"], f"{args}: joint plans differ"
        assert got["searches"] == want["searches"], f"{args}: bounded joint searches differ"
        assert got["pairs"] == want["pairs"], f"{args}: goal pairs differ"
        plans += sum(p is not None for p in want["plans"].values())
        searches += len(want["searches"])
        found += sum(s["plan"] is not None and len(s["plan"]) > 0 for s in want["searches"])
    assert plans >= 5 and searches >= 300 and found >= 200  # the file really exercises the joint search


if __name__ == "__main__" and "--write" in sys.argv:
    data = {"trajectories": [{"args": list(a), **run_trajectory(*a)} for a in TRAJECTORIES]}
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_bytes(gzip.compress(json.dumps(data, separators=(",", ":")).encode(), mtime=0))
    print(GOLDEN, GOLDEN.stat().st_size, "bytes")
