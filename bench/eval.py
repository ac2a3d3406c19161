"""Evaluation speed on the embedded simulator: fixed-episode generation, the expert, and its planning cost.

Figures (each baseline is measured in the same run, on the same episodes):
- eval.generate_ms_per_episode: drawing one fixed episode (scene reset, TV placement, starts, goal poses);
- eval.expert_s_per_episode against eval.replay_s_per_episode: the expert's episodes, and the same joint actions
  replayed without any planning (so the ratio is the whole cost of the expert's planning);
- eval.expert_call_us against one joint step (``env.step``): the expert's call includes reading both agents'
  TV visibility, which makes the embedded simulator render the views it computes lazily.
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
from colman.tasks.env import FurnLiftEnv  # noqa: E402
from colman.tasks.episode_sets import fixed_episodes  # noqa: E402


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
    b.save()


if __name__ == "__main__":
    main()
