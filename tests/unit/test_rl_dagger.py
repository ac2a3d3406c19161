"""The DAgger schedule: the expert's probability, its coin flips and when the imitation loss applies."""

from __future__ import annotations

import random

import pytest

from colman.config import DaggerConfig
from colman.rl.maths.dagger import expert_probability, imitation_active, take_expert

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


@pytest.mark.parametrize(
    "episode, p", [(0, 0.9), (2500, 0.675), (5000, 0.45), (9000, 0.09), (10_000, 0.0), (10_001, 0.0), (99_999, 0.0)]
)
def test_expert_probability_schedule(episode, p):
    assert expert_probability(episode, DaggerConfig()) == pytest.approx(p)


def test_expert_probability_configurable():
    cfg = DaggerConfig(warm_episodes=100, expert_prob=1.0)
    assert expert_probability(25, cfg) == pytest.approx(0.75)
    assert expert_probability(5, DaggerConfig(warm_episodes=0)) == 0.0


def test_take_expert_is_a_per_step_coin_flip():
    rng = random.Random(0)
    flips = [take_expert(0.45, rng) for _ in range(20_000)]
    assert abs(sum(flips) / len(flips) - 0.45) < 0.02
    state = rng.getstate()
    assert not take_expert(0.0, rng) and rng.getstate() == state  # p = 0 draws nothing


def test_imitation_whole_run_or_warm_only():
    assert imitation_active(50_000, DaggerConfig())
    assert not imitation_active(50_000, DaggerConfig(imitation_whole_run=False))
    assert imitation_active(10, DaggerConfig(imitation_whole_run=False))
    assert not imitation_active(10, DaggerConfig(imitation_coef=0.0))
