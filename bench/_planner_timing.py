"""The expert's planner on DAgger-like trajectories, call by call (bench/eval.py's ``expert_training_*`` figures).

:func:`record` runs the trajectories with the planner of the colman it imports, timing it, and keeps what it saw:
per episode the action set, the seed, the start states of the near-goal joint searches and every planner call's
state. :func:`replay` times a planner on the states of such a record. ``bench/eval.py --baseline-rev REV`` replays
this tree's record with the planner of git revision REV: it runs this file as a script with a worktree of REV
first on ``PYTHONPATH`` (``python bench/_planner_timing.py RECORD.json OUT.json``), so the replay touches only the
planner API every revision since the bounded joint search has (``FurnLiftEnv``, ``ExpertPlanner``'s constructor,
``actions_for``, ``_joint_search``, ``_best_pair``, ``joint_plan_bounded``, ``partner_distance``).

Trajectories: in the 20 training scenes, for both action sets, each joint step random with probability 0.4, the
last joint action repeated with probability 0.4 (the agents bump into each other and the joint search runs), else
the expert's; at most ``steps`` joint steps an episode.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ACTION_SETS = ("code", "paper")
#: near-goal joint searches an episode (from :func:`colman.testing.near_starts`)
NEAR_SEARCHES = 4


def _empty() -> dict[str, Any]:
    keys = ("call", "calls", "joint", "joint_calls", "pair", "pair_calls", "near", "near_calls")
    return {k: 0.0 if not k.endswith("calls") else 0 for k in keys}


def _timed_planner(spent: dict[str, Any]) -> type:
    """The planner class of the imported colman, adding up its seconds in joint searches and goal pair choices."""
    from colman.tasks.expert import ExpertPlanner

    class Timed(ExpertPlanner):
        def _timed(self, key: str, call: Any, nodes: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return call(nodes)
            finally:
                spent[key] += time.perf_counter() - t0
                spent[f"{key}_calls"] += 1

        def _joint_search(self, nodes: Any) -> Any:
            return self._timed("joint", super()._joint_search, nodes)

        def _best_pair(self, nodes: Any) -> Any:
            return self._timed("pair", super()._best_pair, nodes)

    return Timed


def _near_searches(base: Any, starts: list[list[int]], spent: dict[str, Any]) -> None:
    """The bounded joint search alone from each start (with the bound tables a planner keeps, where it has them)."""
    from colman.tasks.joint_plan import joint_plan_bounded, partner_distance

    each = base.to_each_goal()
    partner = partner_distance(each, base.valid)
    kwargs: dict[str, Any] = {"partner": partner}
    try:
        from colman.tasks.joint_plan import BoundTables

        kwargs["tables"] = BoundTables(each, partner)  # kept per episode, as the expert keeps them
    except ImportError:  # a revision without kept bound tables
        pass
    for start in starts:
        t0 = time.perf_counter()
        joint_plan_bounded(base.graph, base.goals, base.valid, start, each, **kwargs)
        spent["near"] += time.perf_counter() - t0
        spent["near_calls"] += 1


def record(episodes: int, steps: int = 150, seed: int = 0) -> tuple[dict[str, Any], dict[str, Any]]:
    """(seconds and counts of the planner's calls, joint searches, pair choices, near-goal searches; the record)."""
    from colman.config import SimConfig, TaskConfig
    from colman.tasks.env import FurnLiftEnv
    from colman.testing import near_starts

    spent = _empty()
    planner_cls = _timed_planner(spent)
    out: dict[str, Any] = {"steps": steps, "episodes": []}
    for action_set in ACTION_SETS:
        env = FurnLiftEnv(SimConfig(), TaskConfig(action_set=action_set), frames=False)
        rng = np.random.default_rng(seed)
        try:
            for ep in range(episodes):
                env.reset(seed=seed + ep)
                task = env.task
                base = task.expert
                planner = planner_cls(base.graph, base.goals.tolist(), task.task.min_pickup_distance, base.actions)
                starts = near_starts(base, np.random.default_rng(ep), NEAR_SEARCHES)
                _near_searches(base, starts, spent)
                calls, last = [], None
                for _ in range(steps):
                    if not env.agents:
                        break
                    nodes = [int(task.agent_node(i)) for i in range(2)]
                    hold = bool(task.conditions().hold)
                    t0 = time.perf_counter()
                    acts = planner.actions_for(nodes, hold)
                    spent["call"] += time.perf_counter() - t0
                    spent["calls"] += 1
                    calls.append([*nodes, hold, *acts])
                    u, rand = rng.random(), [int(x) for x in rng.integers(len(env.action_names), size=2)]
                    if last is not None and u < 0.4:
                        act = last
                    elif u < 0.8:
                        act = rand
                    else:
                        act = [env.action_names.index(a) for a in acts]
                    last = act
                    env.step({"agent_0": act[0], "agent_1": act[1]})
                out["episodes"].append({"action_set": action_set, "seed": seed + ep, "near": starts, "calls": calls})
        finally:
            env.close()
    return spent, out


def replay(rec: dict[str, Any]) -> dict[str, Any]:
    """The seconds and counts of :func:`record` for the imported colman's planner on ``rec``'s states, with its
    actions (``actions``: one pair per call) and where that colman was imported from (``colman``)."""
    import colman
    from colman.config import SimConfig, TaskConfig
    from colman.tasks.env import FurnLiftEnv

    spent = _empty()
    planner_cls = _timed_planner(spent)
    envs: dict[str, Any] = {}
    actions = []
    try:
        for e in rec["episodes"]:
            if e["action_set"] not in envs:
                envs[e["action_set"]] = FurnLiftEnv(SimConfig(), TaskConfig(action_set=e["action_set"]), frames=False)
            env = envs[e["action_set"]]
            env.reset(seed=e["seed"])
            task = env.task
            base = task.expert
            planner = planner_cls(base.graph, base.goals.tolist(), task.task.min_pickup_distance, base.actions)
            _near_searches(base, e["near"], spent)
            for n0, n1, hold, *_ in e["calls"]:
                t0 = time.perf_counter()
                acts = planner.actions_for([n0, n1], hold)
                spent["call"] += time.perf_counter() - t0
                spent["calls"] += 1
                actions.append(list(acts))
    finally:
        for env in envs.values():
            env.close()
    return {**spent, "actions": actions, "colman": str(Path(colman.__file__).resolve().parent)}


def mismatches(rec: dict[str, Any], replayed: dict[str, Any]) -> int:
    """Calls where the replayed planner answered otherwise than the recorded one."""
    recorded = [c[3:] for e in rec["episodes"] for c in e["calls"]]
    return sum(a != b for a, b in zip(recorded, replayed["actions"], strict=True))


if __name__ == "__main__":
    record_path, out_path = sys.argv[1:3]
    Path(out_path).write_text(json.dumps(replay(json.loads(Path(record_path).read_text()))))
