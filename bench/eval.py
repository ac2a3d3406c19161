"""Evaluation speed on the embedded simulator: fixed-episode generation, the expert, and its planning cost.

Figures (each baseline is measured in the same run, on the same episodes):
- eval.generate_ms_per_episode: drawing one fixed episode (scene reset, TV placement, starts, goal poses);
- eval.expert_s_per_episode against eval.replay_s_per_episode: the expert's episodes, and the same joint actions
  replayed without any planning (so the ratio is the whole cost of the expert's planning);
- eval.expert_call_us against one joint step (``env.step``): the expert's call includes reading both agents'
  TV visibility, which makes the embedded simulator render the views it computes lazily.
- eval.expert_offpath_call_us: the expert's planning alone (``ExpertPlanner.actions_for``) on training-like
  trajectories (each step a random joint action with probability 0.9, else the expert's; 150 joint steps), so
  most states are off the expert's path, against the old planner (a forward search per new pose, the full
  joint-pose search re-run whenever the agents obstruct each other, no per-state cache) on the same states.
- eval.expert_training_call_us: the planner (``actions_for``) on DAgger-like trajectories in the 20 training
  scenes (each joint step random with probability 0.4, the last joint action repeated with probability 0.4, so
  the agents bump into each other and the joint search runs, else the expert's), against the planner before
  issue 19 (bench/_expert_before19.py) on the same states; eval.expert_training_joint_search_ms and
  eval.expert_training_best_pair_us split out its joint searches (with the tables an episode's first search
  makes) and goal pair choices, and
  eval.joint_search_near_ms times the bounded joint search alone from start states next to each other by the
  goals (the golden test's). eval.expert_training_mismatches counts calls where the two planners disagree (0).
Short by default (2 scenes x 10 episodes); ``COLMAN_BENCH_EPISODES`` changes the count per scene
(``COLMAN_BENCH_TRAINING_EPISODES``: the DAgger-like trajectories per action set, default 20).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402
from _expert_before19 import PlannerBefore19  # noqa: E402
from _expert_before19 import joint_plan_bounded as joint_plan_bounded_before19  # noqa: E402
from colman.config import SimConfig, TaskConfig  # noqa: E402
from colman.tasks.env import FurnLiftEnv  # noqa: E402
from colman.tasks.episode_sets import fixed_episodes  # noqa: E402
from colman.tasks.expert import ExpertPlanner  # noqa: E402
from colman.tasks.joint_plan import BoundTables, joint_plan, joint_plan_bounded, partner_distance  # noqa: E402


class _OldPlanner(ExpertPlanner):
    """The planner before the cheap paths: the baseline of eval.expert_offpath_call_us."""

    shares = False  # it runs on the env's graph: keep its answers (and work) its own

    def to_goals(self, node: int) -> np.ndarray:
        if node not in self._from:
            self._from[node] = self.graph.distances_from(node)[self.goals].astype(np.int64)
        return self._from[node]

    def _to_target(self, target: int, blocked=None) -> np.ndarray:
        key = (target, blocked)
        if key not in self._to:
            self._to[key] = self.graph.distances_to([target], [blocked] if blocked is not None else [])
        return self._to[key]

    def _joint_search(self, nodes):
        return joint_plan(self.graph, self.goals, self.valid, nodes)

    def actions_for(self, nodes, conditions_hold: bool) -> tuple[str, str]:
        self._memo.clear()
        return super().actions_for(nodes, conditions_hold)


def offpath(env: FurnLiftEnv, episodes: int, steps: int = 150, seed: int = 0) -> tuple[float, float, int]:
    """Mean seconds per planner call (new, old) over training-like trajectories, and the number of calls."""
    rng = np.random.default_rng(seed)
    task = env.task
    new, old = [], []
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        base = task.expert
        legacy = _OldPlanner(base.graph, base.goals.tolist(), task.task.min_pickup_distance, base.actions)
        for _ in range(steps):
            if not env.agents:
                break
            nodes = [task.agent_node(i) for i in range(2)]
            hold = task.conditions().hold
            t0 = time.perf_counter()
            acts = base.actions_for(nodes, hold)
            t1 = time.perf_counter()
            legacy.actions_for(nodes, hold)
            old.append(time.perf_counter() - t1)
            new.append(t1 - t0)
            if rng.random() < 0.9:
                acts = tuple(task.actions[int(rng.integers(len(task.actions)))] for _ in range(2))
            env.step({f"agent_{i}": env.action_names.index(a) for i, a in enumerate(acts)})
    return sum(new) / len(new), sum(old) / len(old), len(new)


class _Timed:
    """Adds up the seconds a planner spends in its joint searches and goal pair choices."""

    def _timed(self, key, call, nodes):
        t0 = time.perf_counter()
        try:
            return call(nodes)
        finally:
            self.spent[key] += time.perf_counter() - t0
            self.spent[f"{key}_calls"] += 1

    def _joint_search(self, nodes):
        return self._timed("joint", super()._joint_search, nodes)

    def _best_pair(self, nodes):
        return self._timed("pair", super()._best_pair, nodes)


class _TimedNew(_Timed, ExpertPlanner):
    pass


class _TimedBefore19(_Timed, PlannerBefore19):
    pass


def training_like(episodes: int, steps: int = 150, seed: int = 0) -> dict[str, dict[str, float]]:
    """Seconds (per planner: calls, joint searches, pair choices, near-goal searches) on DAgger-like trajectories."""
    out = {w: {"call": 0.0, "calls": 0, "joint": 0.0, "joint_calls": 0, "pair": 0.0, "pair_calls": 0, "near": 0.0}
           for w in ("new", "old")}  # fmt: skip
    out["new"]["mismatches"] = 0
    near_calls = 0
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "unit"))
    from test_task_expert_golden import _near_starts

    for action_set in ("code", "paper"):
        env = FurnLiftEnv(SimConfig(), TaskConfig(action_set=action_set), frames=False)
        rng = np.random.default_rng(seed)
        for ep in range(episodes):
            env.reset(seed=seed + ep)
            task = env.task
            base = task.expert
            planners = {}
            for w, cls in (("new", _TimedNew), ("old", _TimedBefore19)):
                planners[w] = cls(base.graph, base.goals.tolist(), task.task.min_pickup_distance, base.actions)
                planners[w].spent = out[w]
            each = base.to_each_goal()
            partner = partner_distance(each, base.valid)
            tables = BoundTables(each, partner)  # kept per episode, as the expert keeps them
            for start in _near_starts(base, np.random.default_rng(ep), 4):
                args = (base.graph, base.goals, base.valid, start, each)
                t0 = time.perf_counter()
                joint_plan_bounded(*args, partner=partner, tables=tables)
                t1 = time.perf_counter()
                joint_plan_bounded_before19(*args, partner=partner)
                out["new"]["near"] += t1 - t0
                out["old"]["near"] += time.perf_counter() - t1
                near_calls += 1
            last = None
            for _ in range(steps):
                if not env.agents:
                    break
                nodes = [task.agent_node(i) for i in range(2)]
                hold = task.conditions().hold
                acts = {}
                for w in ("new", "old"):
                    t0 = time.perf_counter()
                    acts[w] = planners[w].actions_for(nodes, hold)
                    out[w]["call"] += time.perf_counter() - t0
                    out[w]["calls"] += 1
                out["new"]["mismatches"] += acts["new"] != acts["old"]
                u, rand = rng.random(), [int(x) for x in rng.integers(len(env.action_names), size=2)]
                if last is not None and u < 0.4:
                    act = last
                elif u < 0.8:
                    act = rand
                else:
                    act = [env.action_names.index(a) for a in acts["new"]]
                last = act
                env.step({"agent_0": act[0], "agent_1": act[1]})
        env.close()
    for w in ("new", "old"):
        out[w]["near_calls"] = near_calls
    return out


def main() -> None:
    b = Bench("eval")
    n = int(os.environ.get("COLMAN_BENCH_EPISODES", "10"))
    scenes = ["FloorPlan226", "FloorPlan227"]
    env = FurnLiftEnv(SimConfig(), TaskConfig(scenes=",".join(scenes)), frames=False)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        eps, _ = fixed_episodes(env.task, scenes, n, cache_dir=tmp)
        b.report("generate_ms_per_episode", 1000 * (time.perf_counter() - t0) / len(eps), "ms")
    # the expert, timing its calls and the steps separately
    actions, calls, steps, success = [], [], [], 0
    t_expert = time.perf_counter()
    for spec in eps:
        env.reset(options={"episode": spec})
        seq = []
        while env.agents:
            t0 = time.perf_counter()
            acts = env.expert_actions()
            t1 = time.perf_counter()
            _, _, term, _, infos = env.step(acts)
            steps.append(time.perf_counter() - t1)
            calls.append(t1 - t0)
            seq.append(acts)
        success += int(term["agent_0"])
        actions.append(seq)
    t_expert = time.perf_counter() - t_expert
    # baseline: the same joint actions without planning, on a fresh simulator (its view cache cold, as the expert's was)
    env.close()
    env = FurnLiftEnv(SimConfig(), TaskConfig(scenes=",".join(scenes)), frames=False)
    env.task.scene_digest(scenes[0])  # start the backend outside the timing, as above
    t_replay = time.perf_counter()
    for spec, seq in zip(eps, actions, strict=True):
        env.reset(options={"episode": spec})
        for acts in seq:
            env.step(acts)
    t_replay = time.perf_counter() - t_replay
    b.compare("expert_s_per_episode", t_expert / len(eps), t_replay / len(eps), "s")
    b.compare("expert_call_us", 1e6 * sum(calls) / len(calls), 1e6 * sum(steps) / len(steps), "us")
    b.report("expert_success", success / len(eps), "fraction")
    b.report("expert_projected_1000_episodes_s", 1000 * t_expert / len(eps), "s")
    env.close()
    env = FurnLiftEnv(SimConfig(), TaskConfig(scenes=",".join(scenes)), frames=False)
    t_new, t_old, n_calls = offpath(env, int(os.environ.get("COLMAN_BENCH_OFFPATH_EPISODES", "6")))
    b.compare("expert_offpath_call_us", 1e6 * t_new, 1e6 * t_old, "us")
    b.report("expert_offpath_calls", n_calls, "calls")
    env.close()
    t = training_like(int(os.environ.get("COLMAN_BENCH_TRAINING_EPISODES", "20")))
    new, old = t["new"], t["old"]
    b.compare("expert_training_call_us", 1e6 * new["call"] / new["calls"], 1e6 * old["call"] / old["calls"], "us")
    b.report("expert_training_calls", new["calls"], "calls")
    if new["joint_calls"]:
        b.compare("expert_training_joint_search_ms", 1e3 * new["joint"] / new["joint_calls"],
                  1e3 * old["joint"] / old["joint_calls"], "ms")  # fmt: skip
    b.report("expert_training_joint_searches", new["joint_calls"], "calls")
    b.compare("expert_training_best_pair_us", 1e6 * new["pair"] / new["pair_calls"],
              1e6 * old["pair"] / old["pair_calls"], "us")  # fmt: skip
    b.compare(
        "joint_search_near_ms", 1e3 * new["near"] / new["near_calls"], 1e3 * old["near"] / old["near_calls"], "ms"
    )
    b.report("expert_training_mismatches", new["mismatches"], "calls")
    b.save()


if __name__ == "__main__":
    main()
