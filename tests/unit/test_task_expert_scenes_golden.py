"""The expert and the step rules over many episodes in one env, against a golden file written before the speed-up of
issue 19's second pass: static scenes keep their pose graph from episode to episode, and the expert now shares its
answers that depend on the graph alone (first moves, goal pairs, distance maps, the joint search's tables) with the
episodes after it, and the task reads the agents' poses and TV visibility once per simulator event. None of that
may change an action, a reward or an episode.

Each env runs episode after episode in two static scenes (the batched trainer's bench set-up), the agents acting
DAgger-like: a random joint action with probability ``p``, the last one again with probability ``sticky``, else the
expert's. Per step the file holds both agents' poses, their TV visibility, the expert's joint action, the rewards and
whether the episode ended; per episode its start poses, the joint plans the expert made and the pairs it dropped.

Written with the code before the change (commit 41df753) by running this file:
``PYTHONPATH=src python tests/unit/test_task_expert_scenes_golden.py --write``. Rewriting it with newer code makes
the test vacuous: rewrite it only when the expert's or the task's behaviour is meant to change, and say so.
"""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from colman.config import SimConfig, TaskConfig
from colman.tasks.env import AGENTS, FurnLiftEnv

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "expert_scenes_golden.json.gz"
SCENES = "FloorPlan201,FloorPlan202"
#: (action set, env seed, p random, p repeat, joint steps in all)
RUNS = [("code", 7, 0.5, 0.2, 900), ("code", 8, 0.2, 0.1, 900), ("paper", 9, 0.4, 0.2, 500)]


def run(action_set: str, seed: int, p: float, sticky: float, steps: int) -> dict[str, Any]:
    task_cfg = TaskConfig(scenes=SCENES, scene_type="static", action_set=action_set, max_agent_steps=120)
    env = FurnLiftEnv(SimConfig(), task_cfg, seed=seed, frames=False)
    rng = np.random.default_rng(seed)
    episodes: list[dict[str, Any]] = []
    try:
        for _ in range(steps):
            if not env.agents:
                env.reset()
                task = env.task
                ex = task.expert
                episodes.append({"scene": task.spec.scene, "starts": [task.agent_node(i) for i in range(2)],
                                 "steps": [], "plans": 0, "dropped": 0})  # fmt: skip
                last, plan, valid = None, None, int(ex.valid.sum())
            ep = episodes[-1]
            expert = env.expert_actions()
            if ex._plan is not plan:
                plan = ex._plan
                ep["plans"] += plan is not None
            acts = None if expert is None else [expert[a] for a in AGENTS]
            u, rand = rng.random(), [int(x) for x in rng.integers(len(env.action_names), size=2)]
            if last is not None and u < sticky:
                act = last
            elif acts is None or u < sticky + p:
                act = rand
            else:
                act = acts
            last = act
            _, rewards, term, trunc, infos = env.step({a: act[i] for i, a in enumerate(AGENTS)})
            ep["steps"].append([*(task.agent_node(i) for i in range(2)), *(infos[a]["tv_visible"] for a in AGENTS),
                                acts, act, [rewards[a] for a in AGENTS], term["agent_0"], trunc["agent_0"]])  # fmt: skip
            ep["dropped"] = valid - int(ex.valid.sum())
        return {"episodes": episodes}
    finally:
        env.close()


def test_many_episodes_per_env_reproduce_the_golden_actions_rewards_and_episodes() -> None:
    golden = json.loads(gzip.decompress(GOLDEN.read_bytes()))
    assert [tuple(r["args"]) for r in golden["runs"]] == [tuple(a) for a in RUNS]
    episodes = plans = 0
    for want in golden["runs"]:
        got = json.loads(json.dumps(run(*want["args"])))
        assert len(got["episodes"]) == len(want["episodes"]), want["args"]
        for k, (g, w) in enumerate(zip(got["episodes"], want["episodes"], strict=True)):
            where = f"{want['args']} episode {k}"
            assert (g["scene"], g["starts"]) == (w["scene"], w["starts"]), f"{where}: another episode"
            for t, (gs, ws) in enumerate(zip(g["steps"], w["steps"], strict=True)):
                assert gs == ws, f"{where} step {t}: got {gs}, golden {ws}"
            assert (g["plans"], g["dropped"]) == (w["plans"], w["dropped"]), f"{where}: plans or dropped pairs differ"
        episodes += len(want["episodes"])
        plans += sum(e["plans"] for e in want["episodes"])
    # the file really runs many episodes per scene, with joint plans among them (no pair fails in these scenes:
    # test_task_expert_shared.py drops pairs on a graph that experts share)
    assert episodes >= 40 and plans >= 3, (episodes, plans)


if __name__ == "__main__" and "--write" in sys.argv:
    data = {"runs": [{"args": list(a), **run(*a)} for a in RUNS]}
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_bytes(gzip.compress(json.dumps(data, separators=(",", ":")).encode(), mtime=0))
    runs = data["runs"]
    print(GOLDEN, GOLDEN.stat().st_size, "bytes;", sum(len(r["episodes"]) for r in runs), "episodes,",
          sum(e["plans"] for r in runs for e in r["episodes"]), "plans,",
          sum(e["dropped"] > 0 for r in runs for e in r["episodes"]), "episodes with dropped pairs")  # fmt: skip
