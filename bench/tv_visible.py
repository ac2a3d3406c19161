"""FurnLift on the embedded simulator: the task's TV-visible questions by ``Event.object_visible`` or by the list.

The task asks each agent's event whether the TV is visible three times a step (the step's pickup conditions, the
expert's, the info dict). The embedded event answers from its view's pixel counts and the distance row; the
baseline, measured in the same run on the same environments, asks as on AI2-THOR: ``metadata["objects"]``, which
makes every object's entry. As the batched trainer's bench config: 16 environments in the two static rooms stepped
in turns, the expert asked first, half random and half expert actions, frames on. Timed blocks of rounds alternate
between the two ways after a warm-up; each figure is the median block rate in process CPU time (OMP_NUM_THREADS=1).

    OMP_NUM_THREADS=1 python bench/tv_visible.py       # about half a minute
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from _common import Bench  # noqa: E402
from colman.config import SimConfig, TaskConfig  # noqa: E402
from colman.tasks.env import FurnLiftEnv  # noqa: E402

ENVS, WARM, BLOCK, BLOCKS = 16, 100, 40, 6  # environments; rounds of one joint step in each


class _Listed:
    """An event with metadata only (as AI2-THOR's): the task reads the objects list."""

    def __init__(self, ev: Any) -> None:
        self.metadata, self._ev = ev.metadata, ev

    @property
    def frame(self) -> np.ndarray:
        return self._ev.frame


def _round(envs: list[FurnLiftEnv], rng: np.random.Generator, seed: list[int]) -> int:
    for env in envs:
        ex = env.expert_action_indices()
        acts = {a: int(rng.integers(len(env.action_names))) for a in env.agents}
        if ex is not None and rng.random() < 0.5:
            acts = dict(zip(env.agents, ex, strict=True))
        _, _, term, trunc, _ = env.step(acts)
        if any(term.values()) or any(trunc.values()):
            seed[0] += 1
            env.reset(seed=seed[0])
    return len(envs)


def main() -> int:
    bench = Bench("tv_visible")
    task = TaskConfig(scenes="FloorPlan201,FloorPlan202", scene_type="static", max_agent_steps=200)
    envs = [FurnLiftEnv(SimConfig(), task) for _ in range(ENVS)]
    embedded = [env.task._event for env in envs]
    rng, seed = np.random.default_rng(0), [0]
    for env in envs:
        seed[0] += 1
        env.reset(seed=seed[0])
    for _ in range(WARM):
        _round(envs, rng, seed)
    rates: dict[str, list[float]] = {"fast": [], "list": []}
    for _ in range(BLOCKS):
        for kind in ("fast", "list"):
            for env, ev in zip(envs, embedded, strict=True):
                env.task._event = ev if kind == "fast" else (lambda i, ev=ev: _Listed(ev(i)))
            t0, n = time.process_time(), 0
            for _ in range(BLOCK):
                n += _round(envs, rng, seed)
            rates[kind].append(n / (time.process_time() - t0))
    for env in envs:
        env.close()
    fast, base = statistics.median(rates["fast"]), statistics.median(rates["list"])
    bench.compare("furnlift84_static16.joint_steps_per_s", fast, base, "joint-steps/s/core", blocks=rates)
    print(f"saved {bench.save()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
