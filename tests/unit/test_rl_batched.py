"""The batched learner (--trainer batched): its loss is the reference's rollout loss, summed over the batch's segments;
episodes are each run once; device selection; channels-last; the CUDA path where CUDA exists."""

from __future__ import annotations

import pytest
import torch

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.errors import ConfigError
from colman.rl.counters import Counters
from colman.rl.maths.losses import a3c_step_terms, expert_log_probs
from colman.rl.problems import Problem
from colman.rl.problems.toy import ToyLiftEnv, ToySyncModel
from colman.rl.strategies.batched.learner import BatchedLearner, ledger_slots
from colman.rl.strategies.batched.policy import (
    BatchedPolicy,
    amp_note,
    cpu_has_bf16,
    make_optimizer,
    prepare_model,
    resolve_device,
)
from colman.rl.strategies.batched.strategy import learner_threads
from small_furnlift import small_furnlift_settings

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

CUDA = torch.cuda.is_available()


def _rollout_losses(problem: Problem, learner: BatchedLearner, model: torch.nn.Module) -> tuple[float, int, int]:
    """Replay the learner's last rollout one environment and one segment at a time, each segment's loss written out
    as Cordial Sync's worker computes a rollout's (A3C averaged over its steps unless it took an expert step, the
    imitation cross-entropy averaged over the steps with an expert pair).

    Each segment (an env's steps of one episode inside the rollout) is replayed alone through a one-environment
    policy from the segment's start state (the rollout's start state, or zeros at an episode start). Returns (sum of
    the segments' losses, segments with expert steps, segments without)."""
    b = learner.last
    assert b is not None
    one = BatchedPolicy(model, torch.device("cpu"))
    cfg, dagger = learner.cfg, learner.dagger
    total, with_expert, without = 0.0, 0, 0
    t_max, n = b.segment.shape
    for i in range(n):
        t = 0
        while t < t_max:
            s = int(b.segment[t, i])
            if s < 0:
                t += 1
                continue
            steps = [u for u in range(t, t_max) if int(b.segment[u, i]) == s]
            state = tuple(x[i : i + 1] for x in b.start_state) if t == 0 else one.initial_state(1)
            outs = []
            for u in steps:
                out, state = one.forward(torch.from_numpy(b.frames[u][i : i + 1]), state, None)
                outs.append(out)
            cols = [i]
            lp, ent, val, joint = one.terms(outs, b.actions[steps][:, cols], b.components[steps][:, cols], True)
            lp, ent, val = lp[:, 0], ent[:, 0], val[:, 0]
            if bool(b.dones[steps[-1], i]):
                boot = torch.zeros_like(val[-1])
            else:
                with torch.no_grad():
                    nxt, _ = one.forward(torch.from_numpy(learner.frames.view[i : i + 1]), state, None)  # type: ignore[index]
                    boot = one.values(nxt)[0]
            took = bool(b.took[steps, i].any())
            loss = torch.zeros(())
            if not took or dagger.a3c_on_expert_rollouts:
                terms = a3c_step_terms(lp, ent, val, b.rewards[steps, i], boot, gamma=cfg.gamma,
                                       gae_lambda=cfg.gae_lambda)  # fmt: skip
                k = len(steps)
                loss = loss - terms.policy_gain.sum() / k + cfg.value_coef * terms.half_sq_error.sum() / k
                loss = loss - cfg.entropy_coef * terms.entropy.sum() / k
            has = b.has_expert[steps, i]
            if bool(has.any()):
                assert joint is not None
                picked = expert_log_probs(joint[:, 0], b.experts[steps, i])[has]
                loss = loss + dagger.imitation_coef * -picked.mean()
            total += float(loss.detach())
            with_expert += took
            without += not took
            t = steps[-1] + 1
    return total, with_expert, without


def _learner(problem: Problem, envs: list, model: torch.nn.Module, train: A3CConfig, dagger: DaggerConfig):  # type: ignore[no-untyped-def]
    policy = BatchedPolicy(model, torch.device("cpu"))
    frozen = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=0.0)  # the weights stay put
    return BatchedLearner(envs, policy, frozen, Counters(n_slots=ledger_slots(len(envs), train.rollout)), train, dagger, run_seed=3,
                          total_episodes=10_000, record=True)  # fmt: skip


@pytest.mark.parametrize(
    ("expert_prob", "a3c_on_expert"), [(0.0, False), (0.5, False), (0.5, True)], ids=["rl", "dagger", "a3c-on-expert"]
)
def test_batched_loss_is_the_sum_of_the_reference_rollout_losses_toy(expert_prob, a3c_on_expert):
    torch.manual_seed(0)
    cfgs = TrainSettings.from_configs({"model": ModelConfig(), "train": A3CConfig(rollout=9), "dagger": DaggerConfig()})
    problem = Problem("toy", cfgs)
    model = ToySyncModel()
    dagger = DaggerConfig(warm_episodes=1_000_000, expert_prob=expert_prob, a3c_on_expert_rollouts=a3c_on_expert)
    envs = [ToyLiftEnv(length=4, max_joint_steps=5 + i) for i in range(3)]  # episodes end inside rollouts
    learner = _learner(problem, envs, model, A3CConfig(rollout=9, gae_lambda=0.9), dagger)
    seen_with, seen_without = 0, 0
    for _ in range(3):  # the later rollouts start from carried-over state
        learner.rollout()
        ref, w, wo = _rollout_losses(problem, learner, model)
        assert learner.last is not None
        assert learner.last.loss == pytest.approx(ref, rel=1e-5, abs=1e-6)
        seen_with, seen_without = seen_with + w, seen_without + wo
    assert learner.last.dones.any()  # at least one episode ended mid-rollout
    if expert_prob > 0:
        assert seen_with > 0 and seen_without > 0  # both kinds of segment were in the batches


@pytest.mark.parametrize("head", ["sync", "central"])
def test_batched_loss_is_the_sum_of_the_reference_rollout_losses_furnlift(tmp_path, monkeypatch, head):
    monkeypatch.setenv("COLMAN_CACHE_DIR", str(tmp_path / "cache"))
    cfgs = small_furnlift_settings(head)
    problem = Problem("furnlift", cfgs)
    torch.manual_seed(1)
    model = problem.build_model()
    envs = [problem.make_env("train", i, size=84) for i in range(2)]
    learner = _learner(problem, envs, model, cfgs["train"], cfgs["dagger"])  # type: ignore[arg-type]
    try:
        for _ in range(2):
            learner.rollout()
            ref, _, _ = _rollout_losses(problem, learner, model)
            assert learner.last is not None and learner.last.loss == pytest.approx(ref, rel=1e-4, abs=1e-5)
        assert learner.last.dones.any()
    finally:
        learner.close()


def test_every_episode_runs_once_and_the_update_count_is_one_per_rollout():
    envs = [ToyLiftEnv(length=4, max_joint_steps=6) for _ in range(4)]
    model = ToySyncModel()
    counters = Counters(n_slots=ledger_slots(4, 5))
    learner = BatchedLearner(
        envs, BatchedPolicy(model, torch.device("cpu")), make_optimizer(model, 1e-3), counters,
        A3CConfig(rollout=5), DaggerConfig(warm_episodes=10), run_seed=1, total_episodes=37,
    )  # fmt: skip
    seen, rollouts = [], 0
    while True:
        more, logs = learner.rollout()
        seen += [log.episode for log in logs]
        # what a checkpoint now would store: the logged episodes complete, every running one pending (a resume
        # runs those again), none forgotten
        state = counters.checkpoint_state()
        running = {s.episode for s in learner.slots if s.episode is not None}
        assert state["episodes"] == len(seen) and set(state["pending_episodes"]) == running
        assert sorted([*seen, *running]) == list(range(state["next_episode"]))
        if not more:
            break
        rollouts += 1
    assert sorted(seen) == list(range(37))  # each index once, none lost, none doubled
    assert counters.snapshot()["episodes"] == 37 and counters.updates == rollouts
    assert all(log.agent_steps > 0 for log in logs) or not logs


def test_device_auto_falls_back_to_the_cpu_with_a_note(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    notes: list[str] = []
    assert resolve_device("auto", note=notes.append) == torch.device("cpu")
    assert len(notes) == 1 and "no CUDA device" in notes[0] and "CPU" in notes[0]
    assert resolve_device("cpu", note=notes.append) == torch.device("cpu") and len(notes) == 1
    with pytest.raises(ConfigError, match="--device cuda: torch sees no CUDA device"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto", note=notes.append) == torch.device("cuda") and len(notes) == 1


def test_the_learner_takes_the_cpus_the_samplers_leave():
    assert learner_threads(0, 0, 2) == 2  # this machine: every CPU, the environments in the learner process
    assert learner_threads(0, 14, 16) == 2  # a 16-CPU GPU machine with the automatic 14 samplers
    assert learner_threads(0, 4, 2) == 1  # never none
    assert learner_threads(3, 0, 16) == 3  # --threads as given


def test_batched_trainer_config_rules():
    assert A3CConfig().trainer == "hogwild"  # the paper's A3C stays the default
    A3CConfig(trainer="batched", distributed=True)  # --distributed is the batched learner over ranks
    with pytest.raises(ConfigError):
        A3CConfig(trainer="nope")
    # what only the batched learner does is refused with the hogwild workers, not silently ignored
    with pytest.raises(ConfigError, match=r"--amp\) needs --trainer batched or --distributed"):
        A3CConfig(amp=True)
    with pytest.raises(ConfigError, match=r"--device cuda\) needs --trainer batched or --distributed"):
        A3CConfig(device="cuda")
    A3CConfig(trainer="batched", amp=True, device="cuda")
    A3CConfig(distributed=True, amp=True)
    A3CConfig(device="cpu")  # the hogwild workers' own place


def test_channels_last_weights_give_the_same_policy():
    from colman.policies.registry import build_model

    torch.manual_seed(0)
    ref = build_model(ModelConfig(encoder="cnn", head="sync"), n_agents=2, n_actions=5)
    fast = build_model(ModelConfig(encoder="cnn", head="sync"), n_agents=2, n_actions=5)
    fast.load_state_dict(ref.state_dict())
    prepare_model(fast, torch.device("cpu"))
    convs = [m.weight for m in fast.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs and all(w.is_contiguous(memory_format=torch.channels_last) for w in convs)
    assert not all(m.weight.is_contiguous(memory_format=torch.channels_last)
                   for m in ref.modules() if isinstance(m, torch.nn.Conv2d))  # fmt: skip
    frames = torch.randint(0, 256, (3, 2, 84, 84, 3), dtype=torch.uint8)
    a, b = ref(frames, ref.initial_state(3)), fast(frames, fast.initial_state(3))
    assert torch.allclose(a.log_pi, b.log_pi, atol=1e-5) and torch.allclose(a.values, b.values, atol=1e-5)


@pytest.mark.cuda
@pytest.mark.skipif(not CUDA, reason="no CUDA device here: the CUDA path (model, optimiser, frames on the GPU) "
                    "is tested where torch sees one")  # fmt: skip
@pytest.mark.parametrize("amp", [False, True])
def test_cuda_path_trains_on_the_gpu(amp):
    dev = torch.device("cuda")
    model = prepare_model(ToySyncModel(), dev)
    opt = make_optimizer(model, 1e-3)
    envs = [ToyLiftEnv(length=4, max_joint_steps=6) for _ in range(4)]
    learner = BatchedLearner(
        envs, BatchedPolicy(model, dev, amp=amp), opt, Counters(n_slots=ledger_slots(4, 5)), A3CConfig(rollout=5),
        DaggerConfig(warm_episodes=10), run_seed=1, total_episodes=20,
    )  # fmt: skip
    before = [p.detach().clone() for p in model.parameters()]
    while learner.rollout()[0]:
        pass
    assert all(p.device.type == "cuda" for p in model.parameters())
    assert any(not torch.equal(a, p.detach()) for a, p in zip(before, model.parameters(), strict=True))
    assert all(torch.isfinite(p).all() for p in model.parameters())


def test_batched_run_checkpoints_and_resumes(tmp_path):
    from colman.rl.checkpoint import load_checkpoint
    from colman.rl.loop import train
    from colman.tracking.logger import read_metrics
    from colman.tracking.run import open_run

    def cfg(episodes: int) -> dict:
        return TrainSettings.from_configs(
            {
                "run": RunConfig(name="b", runs_dir=str(tmp_path), seed=4),
                "model": ModelConfig(),
                "train": A3CConfig(
                    episodes=episodes,
                    trainer="batched",
                    envs=3,
                    rollout=6,
                    device="cpu",
                    checkpoint_every=10,
                    log_every=5,
                    val_every=10,
                    val_episodes=3,
                    lr=1e-3,
                ),  # fmt: skip
                "dagger": DaggerConfig(warm_episodes=10),
                "emissions": EmissionsConfig(emissions=False),
            }
        )

    first = cfg(20)
    with open_run("train", first) as run:
        r = train(first, run, problem="toy", progress=False)
    assert r.episodes == 20 and r.updates > 0
    ck = load_checkpoint(tmp_path / "b")
    assert ck["counters"]["episodes"] == 20 and ck["configs"]["train"]["trainer"] == "batched"
    rest = cfg(30)
    with open_run("train", rest, resume=True) as run:
        r2 = train(rest, run, problem="toy", progress=False)
    assert r2.episodes == 30 and r2.updates > r.updates
    rows = list(read_metrics(tmp_path / "b"))
    assert [x["step"] for x in rows if "train/success" in x] == [5, 10, 15, 20, 25, 30]
    assert [x["step"] for x in rows if "val/success" in x] == [10, 20, 30]


def test_amp_autocast_runs_in_bfloat16_and_keeps_the_losses_in_float32():
    torch.manual_seed(0)
    model = ToySyncModel()
    policy = BatchedPolicy(model, torch.device("cpu"), amp=True)
    frames = torch.randint(0, 256, (3, 2, 8, 8, 3), dtype=torch.uint8)
    seen: list[torch.dtype] = []
    hook = model.actor.register_forward_hook(lambda m, i, o: seen.append(o.dtype))
    out, _ = policy.forward(frames, policy.initial_state(3))
    hook.remove()
    assert seen == [torch.bfloat16]  # the forward ran under autocast
    assert out.log_pi.dtype == torch.float32 and out.values.dtype == torch.float32  # what the losses read
    learner = BatchedLearner(
        [ToyLiftEnv(length=4, max_joint_steps=6) for _ in range(3)], policy, make_optimizer(model, 1e-3),
        Counters(n_slots=ledger_slots(3, 5)), A3CConfig(rollout=5), DaggerConfig(warm_episodes=10), run_seed=1, total_episodes=9,
        record=True,
    )  # fmt: skip
    learner.rollout()
    assert learner.last is not None and learner.last.loss != 0.0
    assert all(torch.isfinite(p).all() for p in model.parameters())


def test_amp_says_whether_this_cpu_runs_bfloat16_in_hardware():
    """On a CPU without AMX or AVX512-BF16, bfloat16 runs in software, slower than float32: the run says so."""
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    assert amp_note(cpu, False) is None and amp_note(cuda, False) is None
    fast, slow = amp_note(cpu, True, bf16=lambda: True), amp_note(cpu, True, bf16=lambda: False)
    assert fast is not None and "bfloat16 instructions" in fast and "slower" not in fast
    assert slow is not None and "no bfloat16 instructions" in slow and "leave --amp off" in slow
    assert (
        amp_note(cuda, True, bf16=lambda: False)
        == "--amp: the policy forward under bfloat16 autocast (the losses in float32)"
    )
    assert cpu_has_bf16() == bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())  # oneDNN's own answer


def _toy_run(tmp_path, name: str, episodes: int, **train_options) -> None:  # type: ignore[no-untyped-def]
    """A toy-problem training run of ``episodes`` episodes, the first half with the expert's decaying help."""
    from colman.rl.loop import train
    from colman.tracking.run import open_run

    cfg = TrainSettings.from_configs(
        {
            "run": RunConfig(name=name, runs_dir=str(tmp_path), seed=4),
            "model": ModelConfig(),
            "train": A3CConfig(
                episodes=episodes, rollout=6, checkpoint_every=10, log_every=episodes // 2, val_every=0, **train_options
            ),
            "dagger": DaggerConfig(warm_episodes=episodes // 2),
            "emissions": EmissionsConfig(emissions=False),
        }
    )
    with open_run("train", cfg) as run:
        assert train(cfg, run, problem="toy", progress=False).episodes == episodes


def test_a_batched_run_with_amp_says_what_it_runs_on(tmp_path, capsys):
    _toy_run(tmp_path, "amp", 6, trainer="batched", envs=3, device="cpu", amp=True)
    err = capsys.readouterr().err
    assert amp_note(torch.device("cpu"), True) in err.splitlines()


def test_a_goal_conditioned_policy_gets_each_environments_target(tmp_path, monkeypatch):
    """--target A,B with --goal-embedding: each environment's episode has its own class, and the batched forward
    gets them in environment order (the model refuses a forward without goals)."""
    monkeypatch.setenv("COLMAN_CACHE_DIR", str(tmp_path / "cache"))
    cfgs = TrainSettings.from_configs(
        {
            "sim": SimConfig(),
            "task": TaskConfig(
                scenes="FloorPlan201", target="Television,ArmChair", max_start_steps=2, max_agent_steps=12
            ),
            "model": ModelConfig(encoder="cnn", head="sync", goal_embedding="learned"),
            "train": A3CConfig(rollout=8),
            "dagger": DaggerConfig(warm_episodes=1_000_000, expert_prob=0.4),
        }
    )
    problem = Problem("furnlift", cfgs)
    torch.manual_seed(1)
    model = problem.build_model()
    seen: list[list[str]] = []
    forward = model.forward

    def spy(frames, state=None, goal=None):  # type: ignore[no-untyped-def]
        seen.append(list(goal))
        return forward(frames, state, goal=goal)

    monkeypatch.setattr(model, "forward", spy)
    envs = [problem.make_env("train", i, size=84) for i in range(3)]
    learner = _learner(problem, envs, model, cfgs["train"], cfgs["dagger"])  # type: ignore[arg-type]
    try:
        learner.rollout()
        assert learner.last is not None and learner.last.loss is not None
        assert seen and all(len(g) == 3 for g in seen)
        assert seen[-1] == [env.env.task.target for env in envs]  # the bootstrap forward: the current episodes
        assert {c for g in seen for c in g} <= {"Television", "ArmChair"}
    finally:
        learner.close()


def test_the_options_a_trainer_does_not_read_are_named_when_set():
    """--envs/--samplers/--threads belong to the batched learner, --workers/--serial to the hogwild workers: a value
    set away from its default is named in one line (a config file shared by both trainers stays valid)."""
    from colman.rl.strategies.batched.strategy import Batched
    from colman.rl.strategies.hogwild.strategy import Hogwild
    from colman.rl.strategy import unused_options

    assert unused_options(A3CConfig(), *Hogwild.unused) is None  # the defaults: nothing to say
    assert unused_options(A3CConfig(envs=8, samplers=-1, threads=0), *Hogwild.unused) is None
    assert (
        unused_options(A3CConfig(envs=16, threads=2), *Hogwild.unused)
        == "--envs 16, --threads 2: options of --trainer batched, which this run does not use "
        "(the hogwild workers: --workers)"
    )
    assert (
        unused_options(A3CConfig(trainer="batched", workers=4), *Batched.unused)
        == "--workers 4: an option of the hogwild workers, which this run does not use (the batched learner: --envs)"
    )
    assert unused_options(A3CConfig(trainer="batched", envs=3, threads=1), *Batched.unused) is None


@pytest.mark.parametrize("trainer", ["hogwild", "batched"])
def test_a_run_names_the_options_its_trainer_does_not_read(tmp_path, capsys, trainer):
    other = {"envs": 5, "samplers": 0} if trainer == "hogwild" else {"workers": 3}
    _toy_run(tmp_path, trainer, 4, trainer=trainer, serial=trainer == "hogwild", **other)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "which this run does not use" in ln]
    want = "--envs 5, --samplers 0" if trainer == "hogwild" else "--workers 3"
    assert len(lines) == 1 and lines[0].startswith(want + ":")
