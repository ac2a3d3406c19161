"""Shared Adam, checkpoints, resume configs and the worker's DAgger rules, on real torch and the toy task."""

from __future__ import annotations

import pytest
import torch
import torch.multiprocessing as mp

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig
from colman.config.settings import TrainSettings
from colman.errors import CheckpointError, ConfigError
from colman.rl.checkpoint import load_checkpoint, save_checkpoint
from colman.rl.counters import Counters
from colman.rl.loop import train
from colman.rl.problems import Problem
from colman.rl.problems.toy import ToySyncModel
from colman.rl.session import resumed_configs
from colman.rl.strategies.hogwild.pool import make_worker
from colman.rl.strategies.hogwild.shared_optim import SharedAdam, push_gradients
from colman.tracking.run import open_run

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def _step_in_child(model, opt):
    model.weight.grad = torch.ones_like(model.weight)
    opt.step()


def test_shared_adam_state_is_shared_and_amsgrad():
    model = torch.nn.Linear(3, 2, bias=False)
    model.share_memory()
    opt = SharedAdam(model.parameters(), lr=0.1)
    assert opt.defaults["amsgrad"] and opt.defaults["eps"] == 1e-3 and opt.defaults["betas"] == (0.9, 0.999)
    state = opt.state[model.weight]
    assert all(state[k].is_shared() for k in ("step", "exp_avg", "exp_avg_sq", "max_exp_avg_sq"))
    before = model.weight.detach().clone()
    ctx = mp.get_context("spawn")
    p = ctx.Process(target=_step_in_child, args=(model, opt))
    p.start()
    p.join(60)
    assert p.exitcode == 0
    # the child's step moved the parent's weights and the shared step count: Adam's first step is lr * sign(g)
    assert opt.steps_taken() == 1
    assert torch.allclose(model.weight, before - 0.1 * torch.ones_like(before) / (1 + 1e-3), atol=1e-4)
    sd = opt.state_dict()
    opt2 = SharedAdam(model.parameters(), lr=0.1)
    opt2.load_state_dict(sd)
    assert opt2.steps_taken() == 1 and opt2.state[model.weight]["exp_avg"].is_shared()


def test_push_gradients_points_shared_grads_at_local():
    local, shared = torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)
    local(torch.ones(1, 2)).sum().backward()
    push_gradients(local, shared)
    assert shared.weight.grad is local.weight.grad


def test_checkpoint_round_trip_and_damage(tmp_path):
    model = ToySyncModel()
    opt = SharedAdam(model.parameters())
    cfgs = {"train": A3CConfig(episodes=7), "run": RunConfig(seed=3)}
    p = save_checkpoint([tmp_path / "a.pt", tmp_path / "b.pt"], model=model, optimizer=opt,
                        counters={"episodes": 5, "agent_steps": 40, "updates": 9}, configs=cfgs, problem="toy")  # fmt: skip
    ck = load_checkpoint(p)  # weights_only=True inside
    assert ck["counters"] == {"episodes": 5, "agent_steps": 40, "updates": 9}
    assert ck["configs"]["train"]["episodes"] == 7 and ck["problem"] == "toy"
    assert all(torch.equal(ck["policy"]["state_dict"][k], v) for k, v in model.state_dict().items())
    assert (tmp_path / "b.pt").read_bytes() == (tmp_path / "a.pt").read_bytes()
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="is not a checkpoint"):
        load_checkpoint(tmp_path / "bad.pt")
    (tmp_path / "torn.pt").write_bytes((tmp_path / "a.pt").read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(tmp_path / "torn.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"x": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a colman training checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")


def test_resume_may_change_length_but_not_the_experiment():
    stored = {"train": A3CConfig(episodes=10, lr=1e-3).to_dict(), "model": ModelConfig(head="marginal").to_dict()}
    out = resumed_configs(stored, {"train": A3CConfig(episodes=20), "model": ModelConfig()})
    assert out["train"].episodes == 20 and out["train"].lr == 1e-3 and out["model"].head == "marginal"
    with pytest.raises(ConfigError, match="cannot change train.lr"):
        resumed_configs(stored, {"train": A3CConfig(lr=0.5), "model": ModelConfig()})


def _worker(dagger, rollout=50):
    """A hogwild worker (the learner on one toy environment) with its own shared model and Adam."""
    settings = TrainSettings.from_configs(
        {
            "run": RunConfig(seed=1),
            "model": ModelConfig(),
            "train": A3CConfig(rollout=rollout, episodes=3),
            "dagger": dagger,
        }
    )
    shared = ToySyncModel()
    return make_worker(
        0, Problem("toy", settings), shared, SharedAdam(shared.parameters(), lr=1e-3), Counters(n_slots=1)
    )


def _episode(worker):
    """Rollouts of ``worker`` until an episode ends: its log."""
    while True:
        more, logs = worker.rollout()
        assert more
        if logs:
            return logs[0]


def test_a3c_loss_only_without_expert_steps():
    forced = _episode(_worker(DaggerConfig(expert_prob=1.0, warm_episodes=1000)))
    assert "policy" not in forced.losses and forced.losses["imitation"] > 0
    assert forced.expert_steps == forced.agent_steps // 2 and forced.metrics["success"] == 1.0  # the expert solves it
    free = _episode(_worker(DaggerConfig(warm_episodes=0)))
    assert {"policy", "value", "entropy", "imitation"} <= set(free.losses)
    assert free.expert_steps == 0


def test_a_worker_rollout_ends_with_its_episode_and_no_a3c_leaves_the_critic_alone():
    """The hogwild worker's rollouts (Cordial Sync's): one update per rollout, the last one cut at the episode's
    end; a rollout with expert steps has no A3C term, so no gradient reaches the critic (its grads stay None)."""
    worker = _worker(DaggerConfig(expert_prob=1.0, warm_episodes=1000), rollout=3)
    more, logs = worker.rollout()
    assert more and not logs and worker.counters.updates == 1
    assert all(p.grad is None for p in worker.policy.model.critic.parameters())
    assert worker.policy.model.actor.weight.grad is not None  # the imitation term's
    log = _episode(worker)
    assert worker.counters.updates == -(-log.agent_steps // 2 // 3)  # ceil(joint steps / rollout)


def _configs(tmp_path, name, episodes):
    return TrainSettings.from_configs(
        {
            "run": RunConfig(name=name, runs_dir=str(tmp_path), seed=4),
            "model": ModelConfig(),
            "train": A3CConfig(episodes=episodes, serial=True, checkpoint_every=10, log_every=5, val_every=0, lr=1e-3),
            "dagger": DaggerConfig(warm_episodes=10),
            "emissions": EmissionsConfig(emissions=False),
        }
    )


def test_serial_resume_continues_exactly(tmp_path):
    cfg = _configs(tmp_path, "whole", 20)
    with open_run("train", cfg) as run:
        train(cfg, run, problem="toy", progress=False)
    half = _configs(tmp_path, "split", 10)
    with open_run("train", half) as run:
        assert train(half, run, problem="toy", progress=False).episodes == 10
    rest = _configs(tmp_path, "split", 20)
    with open_run("train", rest, resume=True) as run:
        r = train(rest, run, problem="toy", progress=False)
    assert r.episodes == 20 and r.updates == load_checkpoint(tmp_path / "whole")["counters"]["updates"]
    a = load_checkpoint(tmp_path / "whole")["policy"]["state_dict"]
    b = load_checkpoint(tmp_path / "split")["policy"]["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)  # same weights as the uninterrupted run
