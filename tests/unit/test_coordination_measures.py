"""SYNC's coordination measures in each evaluated episode: the mixture weights (their largest, their spread over
the steps) and the agreement with the expert's joint action, against hand-computed values, and consulting the
expert leaves the episodes as they were."""

from __future__ import annotations

import math

import pytest
import torch

from colman.config import A3CConfig, DaggerConfig, EvalConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import EvalSettings, TrainSettings
from colman.evaluation.checkpoint_agent import CheckpointAgent
from colman.evaluation.evaluator import run_episode
from colman.rl.checkpoint import load_checkpoint, save_checkpoint
from colman.rl.episode_loop import JointDiagnostics
from colman.rl.problems import Problem
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import fixed_episodes


def test_mixture_and_expert_measures_by_hand():
    d = JointDiagnostics(pickup_index=4)
    for w in ([0.5, 0.5], [0.9, 0.1], [0.3, 0.7]):
        d.add_mixture(torch.tensor([w]).log())
    d.add_expert([1, 2], [1, 2])  # both agents took the expert's action
    d.add_expert([1, 2], [1, 3])  # one of two
    m = d.metrics()
    assert m["mixture_max_weight"] == pytest.approx((0.5 + 0.9 + 0.7) / 3)
    # each component's weights over the steps: (0.5, 0.9, 0.3) and (0.5, 0.1, 0.7), population sd sqrt(0.0622) each
    sd = math.sqrt(((0.5 - 17 / 30) ** 2 + (0.9 - 17 / 30) ** 2 + (0.3 - 17 / 30) ** 2) / 3)
    assert m["mixture_weight_sd"] == pytest.approx(sd)
    assert m["expert_joint_agreement"] == pytest.approx(0.5) and m["expert_agent_agreement"] == pytest.approx(0.75)
    assert "invalid_prob_mass" not in m  # no joint policy was added: nothing said about it
    assert JointDiagnostics(4).metrics() == {}


def _checkpoint(tmp_path, head: str):
    settings = TrainSettings(run=RunConfig(name="c"), sim=SimConfig(), task=TaskConfig(scenes="FloorPlan201"),
                             model=ModelConfig(cnn_channels=8, head=head), train=A3CConfig(episodes=1),
                             dagger=DaggerConfig())  # fmt: skip
    torch.manual_seed(0)
    path = tmp_path / f"{head}.pt"
    save_checkpoint(path, model=Problem("furnlift", settings).build_model(), optimizer=None,
                    counters={"episodes": 1}, configs=settings, problem="furnlift")  # fmt: skip
    return path


@pytest.mark.parametrize("head", ["sync", "marginal"])
def test_an_evaluated_episode_carries_the_measures_and_consulting_the_expert_changes_nothing(tmp_path, head):
    path = _checkpoint(tmp_path, head)
    settings = EvalSettings(eval=EvalConfig(checkpoint=str(path)), task=TaskConfig(max_agent_steps=30))
    scenes = ["FloorPlan221"]
    env = FurnLiftEnv(SimConfig(), TaskConfig(scenes=scenes[0], max_agent_steps=30))
    specs, _ = fixed_episodes(env.task, scenes, 2, cache_dir=tmp_path / "cache")
    agent = CheckpointAgent(settings, load_checkpoint(str(path)))
    told = [run_episode(env, agent, spec) for spec in specs]

    class NoExpert(CheckpointAgent):  # the same policy, never told the expert's actions
        def reset(self, env, episode):  # type: ignore[no-untyped-def]
            super().reset(env, episode)
            self.env = None

    untold = [run_episode(env, NoExpert(settings, load_checkpoint(str(path))), spec) for spec in specs]
    env.close()
    expert_keys = {"expert_joint_agreement", "expert_agent_agreement"}
    for a, b in zip(told, untold, strict=True):
        assert expert_keys <= set(a) and not expert_keys & set(b)
        assert {k: v for k, v in a.items() if k not in expert_keys} == b  # the same episode, step for step
        assert 0.0 <= a["expert_joint_agreement"] <= a["expert_agent_agreement"] <= 1.0
        if head == "sync":  # two components: the largest weight is in [1/2, 1]
            assert 0.5 <= a["mixture_max_weight"] <= 1.0 and a["mixture_weight_sd"] >= 0.0
        else:
            assert "mixture_max_weight" not in a
