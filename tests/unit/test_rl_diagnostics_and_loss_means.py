"""The joint-policy diagnostics reach validation rows and eval records; resume honours explicit options; episode
loss means are over the rollouts each loss was applied to."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from colman.config import A3CConfig
from colman.rl.episode_loop import JointDiagnostics, mean_metrics, run_episodes
from colman.rl.problems.toy import ToyLiftEnv, ToyPolicy, ToySyncModel
from colman.rl.session import resumed_configs

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def test_joint_diagnostics_are_step_means_by_hand():
    d = JointDiagnostics(pickup_index=1)
    assert d.metrics() == {}
    # step 1: uniform over 2x2 actions (pickup = index 1): exactly one picks up on (0,1), (1,0): 0.5; rank one: 0
    d.add(torch.full((2, 2), 0.25).log())
    # step 2: both pick up or neither, 1/2 each: invalid 0; marginals (1/2, 1/2) -> product 1/4 everywhere,
    # |0.5 - 0.25| * 2 + |0 - 0.25| * 2 = 1.0
    d.add(torch.tensor([[0.5, 0.0], [0.0, 0.5]]).clamp_min(1e-300).log())
    m = d.metrics()
    assert m["invalid_prob_mass"] == pytest.approx((0.5 + 0.0) / 2)
    assert m["dist_to_low_rank"] == pytest.approx((0.0 + 1.0) / 2)


def test_validation_episodes_carry_the_joint_diagnostics():
    torch.manual_seed(0)
    policy = ToyPolicy(ToySyncModel())
    env = ToyLiftEnv()
    rows = run_episodes(env, policy, [1_000_000, 1_000_001], seed=3)
    for r in rows:
        assert 0.0 <= r["invalid_prob_mass"] <= 1.0 and r["dist_to_low_rank"] >= 0.0
    # recomputed by hand for the first episode from the policy's own joint distributions
    gen = torch.Generator().manual_seed(3 * 100_003)
    frames, state, inv, steps = env.reset_eval(1_000_000), policy.initial_state(), [], 0
    with torch.no_grad():
        while True:
            out, state = policy.forward(frames, state)
            p = policy.joint_log_probs(out).double().exp().numpy()
            inv.append(p[4, :4].sum() + p[:4, 4].sum())
            frames, _, done, _ = env.step(policy.sample(out, gen)[0])
            steps += 1
            if done:
                break
    assert rows[0]["invalid_prob_mass"] == pytest.approx(float(np.mean(inv)))
    assert not math.isnan(mean_metrics(rows)["invalid_prob_mass"])


def test_resume_honours_an_explicit_option_equal_to_its_default():
    stored = {"train": A3CConfig(episodes=30, log_every=1).to_dict()}
    # --episodes 100000 and --log-every 100 are the defaults: without the explicit set they were ignored
    out = resumed_configs(stored, {"train": A3CConfig()}, {"train": {"episodes", "log_every"}})
    assert out["train"].episodes == 100_000 and out["train"].log_every == 100
    assert resumed_configs(stored, {"train": A3CConfig()})["train"].episodes == 30  # not given: the run's own
    with pytest.raises(Exception, match="cannot change train.lr"):
        resumed_configs(  # an explicit --lr 1e-4 (the default) on a run trained with 1e-3 is a change
            {"train": A3CConfig(lr=1e-3).to_dict()}, {"train": A3CConfig()}, {"train": {"lr"}}
        )


def test_episode_loss_means_are_over_the_rollouts_each_loss_was_applied_to(monkeypatch):
    import colman.rl.strategies.batched.learner as learner_mod
    from colman.config import DaggerConfig, ModelConfig, RunConfig
    from colman.config.settings import TrainSettings
    from colman.rl.counters import Counters
    from colman.rl.problems import Problem
    from colman.rl.strategies.hogwild.pool import make_worker
    from colman.rl.strategies.hogwild.shared_optim import SharedAdam

    seen = []
    real = learner_mod.batch_loss

    def spy(*args, **kwargs):
        total, parts = real(*args, **kwargs)
        seen.extend(parts.values())  # a hogwild rollout is one segment
        return total, parts

    monkeypatch.setattr(learner_mod, "batch_loss", spy)
    torch.manual_seed(0)
    settings = TrainSettings.from_configs({
        "run": RunConfig(seed=1), "model": ModelConfig(), "train": A3CConfig(rollout=1, episodes=1),
        "dagger": DaggerConfig(expert_prob=0.5, warm_episodes=1000),
    })  # fmt: skip
    shared = ToySyncModel()
    w = make_worker(0, Problem("toy", settings), shared, SharedAdam(shared.parameters(), lr=1e-3), Counters(n_slots=1))
    logs: list = []
    while not logs:
        more, logs = w.rollout()
        assert more
    log = logs[0]
    with_a3c = [p for p in seen if "policy" in p]
    assert 0 < len(with_a3c) < len(seen)  # one-step rollouts: some took the expert's action, some did not
    # the policy loss is the mean over the rollouts it was applied to, not diluted by the expert rollouts
    assert log.losses["policy"] == pytest.approx(sum(p["policy"] for p in with_a3c) / len(with_a3c))
    assert log.losses["imitation"] == pytest.approx(sum(p["imitation"] for p in seen) / len(seen))
