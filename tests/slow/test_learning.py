"""Learning tests (make test-slow): the trainer must actually learn, in minutes.

- toy lifting task, hogwild pool of 2 workers with validation: validation success goes from ~0 to a clear
  success rate and the imitation loss falls;
- FurnLift, easy configuration of the real task (one static scene, starts within 3 joint steps of a valid goal pair,
  ``--max-start-steps 3``, 20 joint steps per episode), CNN+SYNC, hogwild pool of 2 workers and the batched learner
  (``--trainer batched`` as it runs by default, also with ``--amp`` where the CPU has bfloat16 instructions, and
  with the reference's A3C update, ``--algo a3c``) with the same assertions,
  ~3 minutes each: the policy
  evaluated alone (no expert) on 40 fixed episodes of the same configuration goes from ~0 untrained to a clear
  success rate, and the imitation loss falls. Margins from measured runs in docs/train.md.
"""

from __future__ import annotations

import pytest

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.rl.adapters import copy_weights
from colman.rl.episode_loop import mean_metrics, run_episodes
from colman.rl.loop import Trainer, train
from colman.rl.strategies.batched.policy import cpu_has_bf16
from colman.tracking.logger import read_metrics
from colman.tracking.run import open_run

pytestmark = pytest.mark.slow


def _curves(run_dir):
    rows = list(read_metrics(run_dir))
    val = [r["val/success"] for r in rows if "val/success" in r]
    imit = [r["loss/imitation"] for r in rows if "loss/imitation" in r]
    return val, imit


def test_toy_agents_learn_to_lift(tmp_path):
    cfg = TrainSettings.from_configs(
        {
            "run": RunConfig(name="toy", runs_dir=str(tmp_path), seed=2),
            "model": ModelConfig(),
            "train": A3CConfig(
                episodes=800, workers=2, checkpoint_every=400, log_every=50, val_every=100, val_episodes=40, lr=1e-3
            ),  # fmt: skip
            "dagger": DaggerConfig(warm_episodes=300),
            "emissions": EmissionsConfig(emissions=False),
        }
    )
    with open_run("train", cfg) as run:
        result = train(cfg, run, problem="toy", progress=False)
    assert result.episodes == 800
    val, imit = _curves(tmp_path / "toy")
    assert val[0] <= 0.3, val  # ~0 before it has learned (random-ish policy)
    assert max(val[-3:]) >= 0.8, val  # a clear success rate at the end
    assert sum(imit[-3:]) / 3 < 0.5 * sum(imit[:3]) / 3, imit


def _success(trainer: Trainer, env, keys) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """The trainer's current shared model, alone on the fixed episodes (sampled actions, seeded per episode)."""
    policy = trainer.problem.policy(trainer.problem.build_model())
    copy_weights(policy.model, trainer.model, trainable_only=False)
    return mean_metrics(run_episodes(env, policy, keys, seed=7))


#: how each trainer runs the easy configuration: the hogwild pool of 2 workers (the paper's A3C), the batched
#: learner as it runs by default (8 environments, 10-joint-step rollouts, the PPO recipe), and the batched learner
#: with the reference's A3C update on 4 environments and 5-joint-step rollouts (episodes here are 5-20 joint steps:
#: short rollouts keep the number of updates near the hogwild pool's ~1 per episode)
TRAINERS = {
    "hogwild": {"workers": 2},
    "batched": {"trainer": "batched", "device": "cpu"},
    "batched-a3c": {"trainer": "batched", "algo": "a3c", "envs": 4, "rollout": 5, "device": "cpu"},
}
#: and the batched learner with ``--amp`` (bfloat16 forward), where this CPU runs bfloat16 in hardware
TRAINERS["batched-amp"] = {**TRAINERS["batched"], "amp": True}


@pytest.mark.timeout(1800)  # minutes each; more on a machine shared with other jobs
@pytest.mark.parametrize("trainer", list(TRAINERS))
def test_furnlift_easy_config_learns_to_lift(tmp_path, monkeypatch, trainer):
    label = trainer  # the parametrisation (``trainer`` is the Trainer below)
    if TRAINERS[label].get("amp") and not cpu_has_bf16():
        pytest.skip("no bfloat16 instructions (AMX or AVX512-BF16) on this CPU: --amp would run in software, for hours")
    monkeypatch.setenv("COLMAN_CACHE_DIR", str(tmp_path / "cache"))  # the fixed episodes are generated here
    scene = "FloorPlan201"
    cfg = TrainSettings.from_configs(
        {
            "run": RunConfig(name="fl", runs_dir=str(tmp_path), seed=1),
            "sim": SimConfig(),
            "task": TaskConfig(scenes=scene, scene_type="static", max_start_steps=3, max_agent_steps=40),
            "model": ModelConfig(encoder="cnn", head="sync"),
            "train": A3CConfig(
                episodes=800,
                checkpoint_every=10_000,
                log_every=50,
                val_every=0,
                val_scenes=scene,
                lr=1e-3,
                **TRAINERS[trainer],
            ),  # fmt: skip
            # expert-led for the first half (probability 0.9 decaying to 0 at episode 400), then the policy alone
            "dagger": DaggerConfig(warm_episodes=400),
            "emissions": EmissionsConfig(emissions=False),
        }
    )
    with open_run("train", cfg, tensorboard=False) as run:
        trainer = Trainer(cfg, run, progress=False)
        env = trainer.problem.make_env("val", 0, size=84)  # val = fixed episodes of the same easy configuration
        keys = trainer.problem.eval_keys(env, "val", 40)
        assert all(k.extra["optimal_joint_steps"] <= 3 for k in keys)
        before = _success(trainer, env, keys)
        result = trainer.train()
        after = _success(trainer, env, keys)
        env.close()
    assert result.episodes == 800
    _, imit = _curves(tmp_path / "fl")
    report = f"success {before['success']:.3f} -> {after['success']:.3f}; imitation {[round(x, 2) for x in imit]}"
    print(f"[{label}] {report}")  # shown with pytest -s: the figures docs/train.md quotes
    assert before["success"] <= 0.15, report  # untrained: ~0 (measured 0.05-0.075)
    assert after["success"] >= 0.45 and after["success"] >= before["success"] + 0.35, report  # measured 0.675-0.825
    assert len(imit) == 16 and sum(imit[-4:]) / 4 < 0.8 * sum(imit[:2]) / 2, report  # measured 2.9-3.0 -> 1.4-1.9
