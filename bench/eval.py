"""Evaluation speed on the embedded simulator: fixed-episode generation, the expert, and its planning cost.

Figures (each baseline is measured in the same run, on the same episodes):
- eval.generate_ms_per_episode: drawing one fixed episode (scene reset, TV placement, starts, goal poses);
- eval.expert_s_per_episode against eval.replay_s_per_episode: the expert's episodes, and the same joint actions
  replayed without any planning (so the ratio is the whole cost of the expert's planning);
- eval.expert_call_us against one joint step (``env.step``): the expert's call includes reading both agents'
  TV visibility, which makes the embedded simulator render the views it computes lazily.
- eval.expert_offpath_call_us: the expert's planning alone (``ExpertPlanner.actions_for``) on training-like
  trajectories (each step a random joint action with probability 0.9, else the expert's; 150 joint steps), so
  most states are off the expert's path, against a planner without the cheap paths (a forward search per new
  pose, the full joint-pose search re-run whenever the agents obstruct each other, no per-state cache) on the same
  states;
- eval.expert_training_call_us: the planner (``actions_for``) on DAgger-like trajectories in the 20 training
  scenes (bench/_planner_timing.py: the agents bump into each other and the joint search runs);
  eval.expert_training_joint_search_ms and eval.expert_training_best_pair_us split out its joint searches (with
  the tables an episode's first search makes) and goal pair choices, and eval.joint_search_near_ms times the
  bounded joint search alone from start states next to each other by the goals (the golden test's,
  ``colman.testing.near_starts``). Each of them has as its baseline the planner of git revision ``--baseline-rev``
  on the same states (a worktree of it, replayed in a process of its own), and eval.expert_training_mismatches
  counts the calls where the two planners answer differently (0 while the expert's behaviour is unchanged). The
  default, ``BASELINE_REV``, is the planner before its array-based joint search, its kept bound tables and its
  per-row goal pairs; ``--baseline-rev none`` (or a tree without that revision's history) reports them alone.

Short by default (2 scenes x 10 episodes); ``COLMAN_BENCH_EPISODES`` changes the count per scene
(``COLMAN_BENCH_TRAINING_EPISODES``: the DAgger-like trajectories per action set, default 20).

    python bench/eval.py [--baseline-rev REV|none]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _planner_timing  # noqa: E402
from _common import Bench  # noqa: E402
from colman.config import SimConfig, TaskConfig  # noqa: E402
from colman.tasks.env import FurnLiftEnv  # noqa: E402
from colman.tasks.episode_sets import fixed_episodes  # noqa: E402
from colman.tasks.expert import ExpertPlanner  # noqa: E402
from colman.tasks.joint_plan import joint_plan  # noqa: E402

HERE = Path(__file__).resolve().parent
#: The planner the DAgger-like figures are compared with: the revision before its array-based joint search.
BASELINE_REV = "b11186c"


class _UncachedPlanner(ExpertPlanner):
    """The planner without its cheap paths (the full joint search, nothing kept): eval.expert_offpath_call_us's
    baseline."""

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
        legacy = _UncachedPlanner(base.graph, base.goals.tolist(), task.task.min_pickup_distance, base.actions)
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


def has_revision(rev: str) -> bool:
    """Whether this checkout's git history holds ``rev`` (a source tarball or a shallow clone may not)."""
    probe = ["git", "-C", str(HERE.parent), "cat-file", "-e", f"{rev}^{{commit}}"]
    return subprocess.run(probe, capture_output=True).returncode == 0


def baseline(rev: str, rec: dict) -> dict:
    """The planner of git revision ``rev`` replayed on ``rec``'s states (bench/_planner_timing.py), in a process of
    its own with a worktree of ``rev`` first on its path; the worktree is removed again."""
    root = HERE.parent
    with tempfile.TemporaryDirectory(prefix="colman-baseline-") as tmp:
        tree, rec_path, out_path = Path(tmp) / "tree", Path(tmp) / "record.json", Path(tmp) / "replayed.json"
        add = ["git", "-C", str(root), "worktree", "add", "--detach", "--quiet", str(tree), rev]
        if subprocess.run(add).returncode != 0:
            raise SystemExit(f"--baseline-rev {rev}: git could not check it out (git worktree add failed)")
        try:
            rec_path.write_text(json.dumps(rec))
            path = os.pathsep.join(p for p in (str(tree / "src"), os.environ.get("PYTHONPATH", "")) if p)
            cmd = [sys.executable, str(HERE / "_planner_timing.py"), str(rec_path), str(out_path)]
            subprocess.run(cmd, env={**os.environ, "PYTHONPATH": path}, cwd=tmp, check=True)
            out = json.loads(out_path.read_text())
            if not Path(out["colman"]).is_relative_to(tree.resolve()):
                raise SystemExit(f"--baseline-rev {rev}: the replay imported colman from {out['colman']}, not {tree}")
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description="Evaluation speed: episode generation, the expert, its planning.")
    parser.add_argument("--baseline-rev", metavar="REV", default=BASELINE_REV,
                        help="time the planner of git revision REV on the same DAgger-like states as this tree's "
                        "(the baselines of the expert_training_* and joint_search_near_ms figures; default "
                        f"{BASELINE_REV}; none: no baseline)")  # fmt: skip
    args = parser.parse_args()
    rev = None if args.baseline_rev.lower() == "none" else args.baseline_rev
    if rev is not None and not has_revision(rev):
        if args.baseline_rev != BASELINE_REV:
            raise SystemExit(f"--baseline-rev {rev}: no such revision in this checkout's git history")
        print(f"bench eval: no baseline planner ({rev} is not in this checkout's history): its figures stand alone")
        rev = None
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
    new, rec = _planner_timing.record(int(os.environ.get("COLMAN_BENCH_TRAINING_EPISODES", "20")))
    old = baseline(rev, rec) if rev else None

    def figure(key: str, scale: float, value: str, calls: str, unit: str) -> None:
        mean = scale * new[value] / new[calls] if new[calls] else float("nan")
        if old is None:
            b.report(key, mean, unit)
        else:
            b.compare(key, mean, scale * old[value] / old[calls] if old[calls] else float("nan"), unit,
                      baseline_rev=rev)  # fmt: skip

    figure("expert_training_call_us", 1e6, "call", "calls", "us")
    b.report("expert_training_calls", new["calls"], "calls")
    if new["joint_calls"]:
        figure("expert_training_joint_search_ms", 1e3, "joint", "joint_calls", "ms")
    b.report("expert_training_joint_searches", new["joint_calls"], "calls")
    figure("expert_training_best_pair_us", 1e6, "pair", "pair_calls", "us")
    figure("joint_search_near_ms", 1e3, "near", "near_calls", "ms")
    if old is not None:
        b.report("expert_training_mismatches", _planner_timing.mismatches(rec, old), "calls")
    b.save()


if __name__ == "__main__":
    main()
