"""The batched learner's sampler processes (--samplers K): the same numbers as the environments in the learner
process, a sampler killed mid-rollout is replaced and no episode is lost or doubled, one that keeps dying stops
the run with one clear line, and how the default K is chosen."""

from __future__ import annotations

import os
import signal
from functools import partial
from pathlib import Path

import pytest
import torch

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.errors import TrainingError
from colman.rl.counters import Counters
from colman.rl.problems import Problem
from colman.rl.problems.toy import ToyLiftEnv, ToySyncModel
from colman.rl.strategies.batched.learner import BatchedLearner, ledger_slots
from colman.rl.strategies.batched.policy import BatchedPolicy, make_optimizer
from colman.rl.strategies.batched.samplers import MAX_DEATHS, SamplerPool, frame_shape, resolve_samplers

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def _pool(make, n: int = 4, k: int = 2) -> SamplerPool:  # type: ignore[no-untyped-def]
    return SamplerPool(make, n, k, (2, 8, 8, 3))


def _toy_env(rank: int) -> ToyLiftEnv:
    return ToyLiftEnv(length=4, max_joint_steps=5 + rank)  # episodes of several lengths: they end inside rollouts


class _DyingToyEnv(ToyLiftEnv):
    """Environment 1 SIGKILLs its own sampler in its 4th step (or its 4th expert plan), once (the marker file says
    it already did)."""

    def __init__(self, rank: int, marker: str, where: str) -> None:
        super().__init__(length=4, max_joint_steps=5 + rank)
        self.rank, self.marker, self.where, self.calls = rank, marker, where, 0

    def _maybe_die(self, where: str) -> None:
        self.calls += where == self.where
        if self.rank == 1 and self.calls == 4 and where == self.where and not os.path.exists(self.marker):
            Path(self.marker).touch()
            os.kill(os.getpid(), signal.SIGKILL)

    def step(self, actions):  # type: ignore[no-untyped-def]
        self._maybe_die("step")
        return super().step(actions)

    def expert_actions(self) -> list[int]:
        self._maybe_die("expert")
        return super().expert_actions()


def _dying_env(marker: str, where: str, rank: int) -> ToyLiftEnv:
    return _DyingToyEnv(rank, marker, where)


def _always_dies(rank: int) -> ToyLiftEnv:
    os._exit(3)


class _BrokenToyEnv(ToyLiftEnv):
    def step(self, actions):  # type: ignore[no-untyped-def]
        raise ValueError("the simulator lost its scene")


def _broken_env(rank: int) -> ToyLiftEnv:
    return _BrokenToyEnv()


def _run(envs, *, episodes: int, seed: int = 0, record: bool = False, after_first=None):  # type: ignore[no-untyped-def]
    """Train a toy SYNC model to the end on ``envs`` (a list or a bank); returns (learner, logs, per-rollout loss)."""
    torch.manual_seed(seed)
    model = ToySyncModel()
    counters = Counters(n_slots=ledger_slots(4, 6))
    learner = BatchedLearner(
        envs, BatchedPolicy(model, torch.device("cpu")), make_optimizer(model, 1e-2), counters, A3CConfig(rollout=6),
        DaggerConfig(warm_episodes=20, expert_prob=0.5), run_seed=5, total_episodes=episodes, record=record,
    )  # fmt: skip
    logs, losses = [], []
    try:
        while True:
            more, done = learner.rollout()
            logs += done
            if learner.last is not None:
                losses.append(learner.last.loss)
            if after_first is not None and len(losses) == 1:
                after_first()
            if not more:
                break
    finally:
        learner.close()
    return learner, logs, losses, model


def test_samplers_give_the_numbers_of_the_environments_in_the_learner_process():
    local, logs0, losses0, model0 = _run([_toy_env(i) for i in range(4)], episodes=30, record=True)
    pool = _pool(_toy_env)
    sampled, logs2, losses2, model2 = _run(pool, episodes=30, record=True)
    assert len(losses0) > 5 and losses2 == losses0  # the same loss in every update, exactly
    assert [(x.episode, x.agent_steps, x.expert_steps, x.metrics) for x in logs2] == \
        [(x.episode, x.agent_steps, x.expert_steps, x.metrics) for x in logs0]  # fmt: skip
    for a, b in zip(model0.parameters(), model2.parameters(), strict=True):
        assert torch.equal(a, b)
    assert pool.replaced == 0 and not any(p.is_alive() for p in pool.procs)  # closed: the samplers exited


@pytest.mark.parametrize("where", ["step", "expert"])
def test_a_sampler_killed_mid_rollout_is_replaced_and_every_episode_trains_once(tmp_path, where):
    marker = tmp_path / "killed"
    pool = _pool(partial(_dying_env, str(marker), where))
    first = pool.pids
    notes: list[str] = []
    pool.note = notes.append
    # sampler 0 is killed from outside after the first rollout; sampler 1 kills itself inside its 4th step (or
    # while it plans the expert's next actions, overlapped with the learner's forward)
    learner, logs, _, _ = _run(pool, episodes=30, record=True, after_first=lambda: os.kill(first[0], signal.SIGKILL))
    assert marker.exists() and pool.replaced == 2  # both died, and both were replaced
    assert pool.pids[0] != first[0] and pool.pids[1] != first[1]
    assert sorted(n.split(" replaced")[0] for n in notes) == \
        ["sampler 0 died (exit code -9);", "sampler 1 died (exit code -9);"]  # fmt: skip
    assert learner.reruns >= 3  # the running episodes of environments 0, 2 (sampler 0) and 1, 3 (sampler 1)
    assert sorted(x.episode for x in logs) == list(range(30))  # each index once: none lost, none doubled
    assert learner.counters.snapshot()["episodes"] == 30
    # a re-run episode started over in the environment and in the learner alike: their step counts agree
    assert all(x.agent_steps == x.metrics["ep_length"] for x in logs)


def test_a_sampler_that_keeps_dying_stops_the_run_with_one_line():
    with pytest.raises(TrainingError) as e:
        _pool(_always_dies, 2, 1)
    msg = str(e.value)
    assert msg.startswith(f"sampler 0 died {MAX_DEATHS} times in a row (last exit code 3)") and "\n" not in msg


def test_an_environment_error_in_a_sampler_stops_the_run_naming_it():
    pool = _pool(_broken_env, 2, 1)
    try:
        pool.reset(0, seed=1, want_expert=False)
        with pytest.raises(TrainingError, match="an environment of sampler 0 failed") as e:
            pool.step({0: [0, 0]}, {0: False})
        assert "ValueError: the simulator lost its scene" in str(e.value) and pool.replaced == 0
    finally:
        pool.close()


def test_the_default_sampler_count_follows_the_cpus():
    assert resolve_samplers(-1, envs=8, cpus=2) == 0  # few cores: the learner process steps them
    assert resolve_samplers(-1, envs=8, cpus=7) == 0
    assert resolve_samplers(-1, envs=64, cpus=16) == 14  # two CPUs left to the learner
    assert resolve_samplers(-1, envs=4, cpus=16) == 4  # at most one per environment
    assert resolve_samplers(3, envs=8, cpus=2) == 3 and resolve_samplers(9, envs=4, cpus=2) == 4
    assert A3CConfig().samplers == -1


def test_furnlift_samplers_give_the_numbers_of_the_learner_process(tmp_path, monkeypatch):
    """The real task: frames rendered in two sampler processes give the same losses as in the learner process."""
    monkeypatch.setenv("COLMAN_CACHE_DIR", str(tmp_path / "cache"))
    cfgs = TrainSettings.from_configs({
        "sim": SimConfig(),
        "task": TaskConfig(scenes="FloorPlan201", scene_type="static", max_start_steps=2, max_agent_steps=12),
        "model": ModelConfig(encoder="cnn", head="sync"),
        "train": A3CConfig(rollout=8),
        "dagger": DaggerConfig(warm_episodes=1_000_000, expert_prob=0.4),
    })  # fmt: skip
    problem = Problem("furnlift", cfgs)

    def losses(envs):  # type: ignore[no-untyped-def]
        torch.manual_seed(1)
        model = problem.build_model()
        learner = BatchedLearner(
            envs, BatchedPolicy(model, torch.device("cpu")), make_optimizer(model, 1e-3),
            Counters(n_slots=ledger_slots(2, 8)), cfgs["train"], cfgs["dagger"], run_seed=3, total_episodes=100,
            record=True,
        )  # fmt: skip
        out = []
        try:
            for _ in range(2):
                learner.rollout()
                assert learner.last is not None
                out.append((learner.last.loss, learner.last.dones.clone(), learner.last.took.clone()))
        finally:
            learner.close()
        return out

    from colman.rl.strategies.batched.samplers import make_bank

    local = losses([problem.make_env("train", i, size=84) for i in range(2)])
    sampled = losses(make_bank(problem, 2, 2, 84))
    assert frame_shape(problem, 84) == (2, 84, 84, 3)
    assert local[1][1].any()  # an episode ended (and the next started) inside the rollouts
    for (loss0, dones0, took0), (loss2, dones2, took2) in zip(local, sampled, strict=True):
        assert loss2 == loss0 and torch.equal(dones2, dones0) and torch.equal(took2, took0)


def test_batched_training_with_samplers_counts_every_episode_once(tmp_path):
    from colman.rl.checkpoint import load_checkpoint
    from colman.rl.loop import train
    from colman.tracking.run import open_run

    cfg = TrainSettings.from_configs({
        "run": RunConfig(name="s", runs_dir=str(tmp_path), seed=4),
        "model": ModelConfig(),
        "train": A3CConfig(
            episodes=20,
            trainer="batched",
            envs=3,
            samplers=2,
            rollout=6,
            device="cpu",
            checkpoint_every=10,
            log_every=5,
            val_every=0,
            lr=1e-3,
        ),  # fmt: skip
        "dagger": DaggerConfig(warm_episodes=10),
        "emissions": EmissionsConfig(emissions=False),
    })  # fmt: skip
    with open_run("train", cfg) as run:
        r = train(cfg, run, problem="toy", progress=False)
    ck = load_checkpoint(tmp_path / "s")["counters"]
    assert r.episodes == 20 and ck["episodes"] == 20 and ck["pending_episodes"] == [] and ck["next_episode"] == 20
