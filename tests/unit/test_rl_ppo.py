"""--algo ppo of the batched learner: the clipped surrogate by hand, one pass of one step is A3C's step, the
minibatches replay their environments exactly, and the step count per rollout is passes x minibatches."""

from __future__ import annotations

import copy

import pytest
import torch

from colman.cli.app import main
from colman.config import A3CConfig, DaggerConfig
from colman.errors import ConfigError
from colman.rl.checkpoint import load_checkpoint
from colman.rl.counters import Counters
from colman.rl.maths.losses import ppo_policy_gain
from colman.rl.problems import Problem
from colman.rl.problems.toy import ToyLiftEnv, ToySyncModel
from colman.rl.strategies.batched.learner import BatchedLearner, ledger_slots
from colman.rl.strategies.batched.policy import BatchedPolicy, make_optimizer
from colman.rl.strategies.batched.ppo import minibatches, replay
from small_furnlift import small_furnlift_settings

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def test_the_clipped_surrogate_by_hand():
    old = torch.zeros(4)
    lp = torch.log(torch.tensor([1.5, 0.5, 0.5, 1.5]))  # ratios 1.5, 0.5, 0.5, 1.5
    adv = torch.tensor([2.0, 2.0, -1.0, -1.0])
    gain = ppo_policy_gain(lp, old, adv, 0.2)
    # min(r A, clip(r) A): 1.2 * 2 (clipped above); 0.5 * 2 (the unclipped smaller); 0.8 * -1; 1.5 * -1
    torch.testing.assert_close(gain, torch.tensor([2.4, 1.0, -0.8, -1.5]))
    # at ratio 1 the gradient is A * d log pi, A3C's policy term's (A detached, the old log-prob too)
    x = torch.tensor([0.3, -0.7], requires_grad=True)
    lp1 = x * 2.0
    a = torch.tensor([1.5, -2.0])
    ppo_policy_gain(lp1, lp1.detach(), a, 0.2).sum().backward()
    torch.testing.assert_close(x.grad, a * 2.0)


def _toy_learner(model: torch.nn.Module, train: A3CConfig, n: int, *, record: bool = False, lr: float = 1e-2):
    envs = [ToyLiftEnv(length=4, max_joint_steps=5 + i) for i in range(n)]  # episodes end inside rollouts
    dagger = DaggerConfig(warm_episodes=1_000_000, expert_prob=0.5)  # imitation and A3C segments both
    opt = make_optimizer(model, lr) if lr > 0 else torch.optim.SGD(model.parameters(), lr=0.0)
    return BatchedLearner(envs, BatchedPolicy(model, torch.device("cpu")), opt,
                          Counters(n_slots=ledger_slots(n, train.rollout)), train, dagger, run_seed=3,
                          total_episodes=10_000, record=record)  # fmt: skip


def test_one_pass_of_one_step_takes_the_a3c_step_toy():
    torch.manual_seed(0)
    a3c_model = ToySyncModel()
    ppo_model, start = copy.deepcopy(a3c_model), copy.deepcopy(a3c_model)
    a3c = _toy_learner(a3c_model, A3CConfig(rollout=9, gae_lambda=0.9), 3)
    ppo = _toy_learner(
        ppo_model,
        A3CConfig(rollout=9, gae_lambda=0.9, trainer="batched", algo="ppo", ppo_epochs=1, ppo_minibatches=1),
        3,
        record=True,
    )
    for _ in range(3):  # later rollouts start from carried-over state, through resets
        a3c.rollout()
        ppo.rollout()
    assert ppo.last is not None and ppo.last.dones.any()
    moved = 0.0
    for (name, p), q, s in zip(a3c_model.named_parameters(), ppo_model.parameters(), start.parameters(), strict=True):
        torch.testing.assert_close(q, p, rtol=1e-5, atol=1e-6, msg=name)
        moved = max(moved, float((p - s).detach().abs().max()))
    assert moved > 1e-3  # the steps were taken
    assert a3c.counters.updates == ppo.counters.updates == 3


def _furnlift_pair(tmp_path, monkeypatch, head: str, make_opt, **ppo) -> tuple[list, list]:  # type: ignore[no-untyped-def]
    """Two copies of one FurnLift model, one trained by A3C and one by ``--algo ppo`` (``ppo``: its options), two
    rollouts of 2 environments each (episodes end inside them); returns (the models, their optimisers)."""
    monkeypatch.setenv("COLMAN_CACHE_DIR", str(tmp_path / "cache"))
    cfgs = small_furnlift_settings(head)
    problem = Problem("furnlift", cfgs)
    torch.manual_seed(1)
    models = [problem.build_model()]
    models.append(copy.deepcopy(models[0]))
    opts, learners = [], []
    for model, algo in zip(models, ("a3c", "ppo"), strict=True):
        envs = [problem.make_env("train", i, size=84) for i in range(2)]
        train = A3CConfig(rollout=8, trainer="batched", algo=algo, **ppo)
        opts.append(make_opt(model))
        learners.append(BatchedLearner(envs, BatchedPolicy(model, torch.device("cpu")), opts[-1],
                                       Counters(n_slots=ledger_slots(2, 8)), train, cfgs["dagger"], run_seed=3,
                                       total_episodes=10_000, record=True))  # fmt: skip
    try:
        for _ in range(2):
            for learner in learners:
                learner.rollout()
        assert learners[1].last is not None and learners[1].last.dones.any()
    finally:
        for learner in learners:
            learner.close()
    return models, opts


@pytest.mark.parametrize("head", ["sync", "central"])
def test_one_pass_of_one_step_takes_the_a3c_step_furnlift(tmp_path, monkeypatch, head):
    """The CNN + TBONE model over FurnLift episodes that end inside the rollout (the replay's resets)."""
    models, _ = _furnlift_pair(tmp_path, monkeypatch, head, lambda m: make_optimizer(m, 1e-3), ppo_epochs=1,
                               ppo_minibatches=1)  # fmt: skip
    for (name, p), q in zip(models[0].named_parameters(), models[1].parameters(), strict=True):
        torch.testing.assert_close(q, p, rtol=1e-4, atol=1e-5, msg=name)


class GradientSum(torch.optim.SGD):
    """Weights that stay put, and the sum of the gradients of every step taken."""

    def __init__(self, params) -> None:  # type: ignore[no-untyped-def]
        self.held = [p for p in params if p.requires_grad]
        super().__init__(self.held, lr=0.0)
        self.sum = [torch.zeros_like(p) for p in self.held]
        self.steps = 0

    def step(self, closure=None):  # type: ignore[no-untyped-def, override]
        self.steps += 1
        for s, p in zip(self.sum, self.held, strict=True):
            if p.grad is not None:
                s += p.grad


@pytest.mark.parametrize(("epochs", "parts", "times"), [(1, 2, 1), (2, 1, 2), (1, 3, 1)])
def test_replayed_steps_sum_to_the_a3c_gradient_toy(epochs, parts, times):
    """With the weights held still, the steps' gradients over a pass sum to A3C's gradient of the whole rollout (the
    loss is a sum over segments, and each step's share replays the collection exactly); two passes: twice."""
    torch.manual_seed(4)
    models = [ToySyncModel()]
    models.append(copy.deepcopy(models[0]))
    opts, learners = [], []
    for model, algo in zip(models, ("a3c", "ppo"), strict=True):
        train = A3CConfig(rollout=9, gae_lambda=0.9, grad_clip=0.0, trainer="batched", algo=algo,
                          ppo_epochs=epochs, ppo_minibatches=parts)  # fmt: skip
        opts.append(GradientSum(model.parameters()))
        envs = [ToyLiftEnv(length=4, max_joint_steps=5 + i) for i in range(3)]
        learners.append(BatchedLearner(envs, BatchedPolicy(model, torch.device("cpu")), opts[-1],
                                       Counters(n_slots=ledger_slots(3, 9)), train,
                                       DaggerConfig(warm_episodes=1_000_000, expert_prob=0.5), run_seed=3,
                                       total_episodes=10_000))  # fmt: skip
    for _ in range(2):  # the second rollout starts from carried-over state
        for learner in learners:
            learner.rollout()
    assert opts[0].steps == 2 and opts[1].steps == 2 * epochs * parts
    for a, p in zip(opts[0].sum, opts[1].sum, strict=True):
        torch.testing.assert_close(p, times * a, rtol=1e-4, atol=1e-6)
    assert max(float(a.abs().max()) for a in opts[0].sum) > 1e-3


def test_a_minibatch_replays_its_environments_exactly():
    torch.manual_seed(2)
    model = ToySyncModel()
    train = A3CConfig(rollout=9, trainer="batched", algo="ppo", ppo_epochs=2, ppo_minibatches=2)
    learner = _toy_learner(model, train, 4, record=True, lr=0.0)  # the weights stay put: every replay is the same
    learner.rollout()
    learner.rollout()
    b, rep = learner.last, learner.last_replay
    assert b is not None and rep is not None and bool(rep.zeroed.any())
    whole = torch.stack([o.values for o in replay(learner.policy, rep, b.start_state, torch.arange(4))])
    for cols in (torch.tensor([0, 2]), torch.tensor([1, 3]), torch.tensor([3])):
        part = torch.stack([o.values for o in replay(learner.policy, rep, b.start_state, cols)])
        torch.testing.assert_close(part, whole[:, cols], rtol=1e-5, atol=1e-6)
    # a broken reset (no zeroing after an episode's end) would differ: the check above can fail
    broken = copy.copy(rep)
    broken.zeroed = torch.zeros_like(rep.zeroed)
    other = torch.stack([o.values for o in replay(learner.policy, broken, b.start_state, torch.arange(4))])
    assert not torch.allclose(other, whole)


def test_minibatches_split_every_environment_once():
    g = torch.Generator().manual_seed(0)
    parts = minibatches(7, 3, g)
    assert [len(p) for p in parts] == [3, 3, 1] or sorted(len(p) for p in parts) == [2, 2, 3]
    assert sorted(torch.cat(parts).tolist()) == list(range(7))
    assert all(bool((p[1:] > p[:-1]).all()) for p in parts)


def test_steps_per_rollout_are_passes_times_minibatches():
    torch.manual_seed(0)
    train = A3CConfig(rollout=5, trainer="batched", algo="ppo", ppo_epochs=3, ppo_minibatches=2)
    learner = _toy_learner(ToySyncModel(), train, 4)
    for _ in range(4):
        learner.rollout()
    assert learner.counters.updates == 4 * 3 * 2


def _toy_run(tmp_path, name: str, *args: str) -> int:
    cfg = tmp_path / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\n')
    return main(["train", "--config", str(cfg), "--episodes", "24", "--val-every", "0", "--no-emissions",
                 "--no-progress", "--runs-dir", str(tmp_path / "runs"), "--name", name, *args])  # fmt: skip


def test_the_cli_trains_with_ppo_and_says_so(tmp_path, capsys):
    assert _toy_run(tmp_path, "ppo", "--trainer", "batched", "--envs", "4", "--rollout", "3", "--algo", "ppo",
                    "--ppo-epochs", "2", "--ppo-minibatches", "2") == 0  # fmt: skip
    out = capsys.readouterr()
    assert "--algo ppo (colman's, not the paper's): 2 passes of 2 clipped steps (0.2)" in out.out + out.err
    ck = load_checkpoint(tmp_path / "runs" / "ppo" / "checkpoints" / "last.pt")
    assert ck["counters"]["episodes"] == 24 and ck["counters"]["updates"] % 4 == 0 and ck["counters"]["updates"] > 0


def test_ppo_is_refused_where_it_does_not_apply():
    with pytest.raises(ConfigError, match=r"--algo ppo\) needs --trainer batched"):
        A3CConfig(algo="ppo").validate()
    with pytest.raises(ConfigError, match="use at most 4"):
        A3CConfig(trainer="batched", envs=4, algo="ppo", ppo_minibatches=5).validate()
    A3CConfig(trainer="batched", envs=4, algo="ppo", ppo_minibatches=4).validate()


def test_ppo_options_without_algo_ppo_are_named(tmp_path, capsys):
    assert _toy_run(tmp_path, "a3c", "--trainer", "batched", "--algo", "a3c", "--envs", "2", "--ppo-epochs", "3") == 0
    out = capsys.readouterr()
    assert "--ppo-epochs 3: an option of --algo ppo, which this run does not use" in out.out + out.err


def test_replayed_steps_sum_to_the_a3c_gradient_furnlift(tmp_path, monkeypatch):
    """The CNN + TBONE + SYNC model, two environments replayed one per step."""
    _, opts = _furnlift_pair(tmp_path, monkeypatch, "sync", lambda m: GradientSum(m.parameters()), grad_clip=0.0,
                             ppo_epochs=1, ppo_minibatches=2)  # fmt: skip
    assert opts[1].steps == 2 * opts[0].steps == 4
    for a, p in zip(opts[0].sum, opts[1].sum, strict=True):
        torch.testing.assert_close(p, a, rtol=1e-3, atol=1e-5)
