"""Learning tests (make test-slow): the trainer must actually learn, in minutes.

- toy lifting task, hogwild pool of 2 workers with validation: validation success goes from ~0 to a clear
  success rate and the imitation loss falls;
- FurnLift on one static scene with a short episode cap (serial): the imitation loss falls (the CPU simulator is
  too slow here for the policy alone to reach a clear success rate in minutes).
"""

from __future__ import annotations

import pytest

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.rl.a3c import train
from colman.tracking.logger import read_metrics
from colman.tracking.run import open_run

pytestmark = pytest.mark.slow


def _curves(run_dir):
    rows = list(read_metrics(run_dir))
    val = [r["val/success"] for r in rows if "val/success" in r]
    imit = [r["loss/imitation"] for r in rows if "loss/imitation" in r]
    return val, imit


def test_toy_agents_learn_to_lift(tmp_path):
    cfg = {
        "run": RunConfig(name="toy", runs_dir=str(tmp_path), seed=2),
        "model": ModelConfig(),
        "train": A3CConfig(
            episodes=800, workers=2, checkpoint_every=400, log_every=50, val_every=100, val_episodes=40, lr=1e-3
        ),  # fmt: skip
        "dagger": DaggerConfig(warm_episodes=300),
        "emissions": EmissionsConfig(emissions=False),
    }
    with open_run("train", cfg) as run:
        result = train(cfg, run, problem="toy", progress=False)
    assert result.episodes == 800
    val, imit = _curves(tmp_path / "toy")
    assert val[0] <= 0.3, val  # ~0 before it has learned (random-ish policy)
    assert max(val[-3:]) >= 0.8, val  # a clear success rate at the end
    assert sum(imit[-3:]) / 3 < 0.5 * sum(imit[:3]) / 3, imit


def test_furnlift_imitation_loss_falls(tmp_path):
    cfg = {
        "run": RunConfig(name="fl", runs_dir=str(tmp_path), seed=1),
        "sim": SimConfig(),
        "task": TaskConfig(scenes="FloorPlan201", scene_type="static", max_agent_steps=60),
        "model": ModelConfig(),
        "train": A3CConfig(episodes=100, serial=True, checkpoint_every=1000, log_every=20, val_every=0, lr=1e-3),
        # the expert leads most steps throughout (p ~ 0.9): the states stay those of expert-like trajectories, so
        # the imitation loss measures learning, not a drift to the policy's own (harder) states
        "dagger": DaggerConfig(warm_episodes=1_000_000),
        "emissions": EmissionsConfig(emissions=False),
    }
    with open_run("train", cfg) as run:
        train(cfg, run, progress=False)
    _, imit = _curves(tmp_path / "fl")
    assert len(imit) == 5 and sum(imit[-3:]) / 3 < 0.85 * imit[0], imit  # measured: 2.12 -> 1.58-1.75
