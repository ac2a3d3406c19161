"""Evaluation speed on the embedded simulator: fixed-episode generation, the expert and its planning cost.

Figures (the baseline of each is measured in the same run):
- eval.generate_ms_per_episode: drawing one fixed episode (scene reset, TV placement, starts, goal poses);
- eval.expert_joint_steps_per_s vs the random agent's (the same env without the expert's planning);
- eval.expert_call_us vs eval.env_step_us: one ``env.expert_actions()`` call against one joint step.
Short by default (2 scenes x 10 episodes); ``COLMAN_BENCH_EPISODES`` changes the count per scene.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402
from colman.config import SimConfig, TaskConfig  # noqa: E402
from colman.evaluation.evaluator import evaluate  # noqa: E402
from colman.tasks.env import FurnLiftEnv  # noqa: E402
from colman.tasks.episode_sets import fixed_episodes  # noqa: E402


def main() -> None:
    b = Bench("eval")
    n = int(os.environ.get("COLMAN_BENCH_EPISODES", "10"))
    scenes = ["FloorPlan226", "FloorPlan227"]
    sim, task = SimConfig(), TaskConfig(scenes=",".join(scenes))
    env = FurnLiftEnv(sim, task, frames=False)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        eps, _ = fixed_episodes(env.task, scenes, n, cache_dir=tmp)
        b.report("generate_ms_per_episode", 1000 * (time.perf_counter() - t0) / len(eps), "ms")
    t0 = time.perf_counter()
    expert = evaluate("expert", eps, sim, task, env=env)
    t_exp = time.perf_counter() - t0
    t0 = time.perf_counter()
    rand = evaluate("random", eps, sim, task, env=env)
    t_rand = time.perf_counter() - t0
    steps_exp = sum(r["ep_length"] for r in expert) / 2
    steps_rand = sum(r["ep_length"] for r in rand) / 2
    b.report("expert_s_per_episode", t_exp / len(eps), "s")
    b.compare("expert_joint_steps_per_s", steps_exp / t_exp, steps_rand / t_rand, "steps/s")
    b.report("expert_success", sum(r["success"] for r in expert) / len(expert), "fraction")
    # one expert call against one joint step, in the same states
    env.reset(options={"episode": eps[0]})
    calls, steps = [], []
    while env.agents:
        t0 = time.perf_counter()
        acts = env.expert_actions()
        calls.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        env.step(acts)
        steps.append(time.perf_counter() - t0)
    b.compare("expert_call_us", 1e6 * sum(calls) / len(calls), 1e6 * sum(steps) / len(steps), "us")
    env.close()
    b.save()


if __name__ == "__main__":
    main()
