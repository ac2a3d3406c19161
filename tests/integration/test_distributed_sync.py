"""Two gloo ranks on localhost (spawned processes), each running the batched learner on 2 environments: identical
weights after every update, and the same gradient and weights as one process that takes each update on the
concatenated batch of both ranks' rollouts (4 environments).

The reference below uses only the batched learner's own loss and plain torch: each update, it replays the
policy's forward over the two ranks' recorded rollouts side by side (frames, start states, episode ends), takes
the learner's loss of that 4-environment batch, backpropagates, clips and steps Adam. By linearity, the gradient
of the summed batch loss is the sum of the ranks' gradients, which is what the all-reduce gives each rank.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.rl.checkpoint import load_checkpoint
from colman.rl.counters import Counters
from colman.rl.maths.gradients import clip_grad_inf_norm_
from colman.rl.problems import Problem
from colman.rl.strategies.batched.learner import BatchedLearner, ledger_slots
from colman.rl.strategies.batched.loss import Batch
from colman.rl.strategies.batched.policy import BatchedPolicy, make_optimizer, prepare_model

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

EPISODES, ENVS = 12, 2


def _configs(runs: Path) -> TrainSettings:
    return TrainSettings.from_configs(
        {
            "run": RunConfig(name="sync", runs_dir=str(runs), seed=3),
            "sim": SimConfig(),
            "task": TaskConfig(),
            "model": ModelConfig(),
            # clip 0.3: the summed gradient is clipped in some updates and not in others
            "train": A3CConfig(
                problem="toy",
                episodes=EPISODES,
                envs=ENVS,
                rollout=7,
                lr=1e-3,
                grad_clip=0.3,
                val_every=0,
                log_every=2,
                checkpoint_every=100,
                distributed=True,
                device="cpu",
            ),  # fmt: skip
            # a short warm start: segments with expert steps (imitation only) and without (A3C + imitation)
            "dagger": DaggerConfig(warm_episodes=6),
            "emissions": EmissionsConfig(emissions=False),
        }
    )


_FIELDS = ("actions", "components", "rewards", "dones", "experts", "has_expert", "took", "segment", "bootstrap")


def _rank_main(rank: int, port: int, runs: Path, trace: Path) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port), COLMAN_DIST_BACKEND="gloo")  # fmt: skip
    torch.set_num_threads(1)
    from colman.rl.session import run_distributed

    def on_update(update: int, model: torch.nn.Module, batch: Batch | None) -> None:
        grads = [torch.zeros(0) if p.grad is None else p.grad.clone() for p in model.parameters()]
        rollout = None
        if batch is not None:  # the rank's rollout of this update, as tensors
            rollout = {k: getattr(batch, k) for k in _FIELDS}
            rollout["frames"] = torch.from_numpy(np.stack(batch.frames))
            rollout["start_state"] = list(batch.start_state)
            rollout["episodes"] = torch.tensor(batch.episodes, dtype=torch.long)
        torch.save(
            [[p.detach().clone() for p in model.parameters()], grads, rollout], trace / f"r{rank}-u{update:03d}.pt"
        )

    run_distributed(_configs(runs), progress=False, on_update=on_update, record=True)


def _concatenated(rollouts: list[dict]) -> tuple[Batch, torch.Tensor, list[torch.Tensor]]:
    """The ranks' rollouts side by side: one batch of 2 x ENVS environments (segments renumbered)."""
    segments, offset = [], 0
    for r in rollouts:
        segments.append(torch.where(r["segment"] >= 0, r["segment"] + offset, -1))
        offset += len(r["episodes"])
    cat = {k: torch.cat([r[k] for r in rollouts], dim=1) for k in _FIELDS if k not in ("segment", "bootstrap")}
    batch = Batch(
        frames=[], start_state=(), segment=torch.cat(segments, dim=1),
        episodes=[int(e) for r in rollouts for e in r["episodes"]],
        bootstrap=torch.cat([r["bootstrap"] for r in rollouts]), **cat,
    )  # fmt: skip
    frames = torch.cat([r["frames"] for r in rollouts], dim=1)  # [T, 2 x ENVS, ...]
    state = [torch.cat([r["start_state"][i] for r in rollouts]) for i in range(len(rollouts[0]["start_state"]))]
    return batch, frames, state


def _reference(
    configs: TrainSettings, start: list[torch.Tensor], rollouts: list[list[dict]]
) -> list[tuple[list, list]]:
    """One process, one update per entry of ``rollouts`` (the ranks' rollouts of that update)."""
    train, problem = configs["train"], Problem("toy", configs)
    model = problem.build_model()
    with torch.no_grad():
        for p, t in zip(model.parameters(), start, strict=True):
            p.copy_(t)
    model = prepare_model(model, torch.device("cpu"))
    opt = make_optimizer(model, train.lr)
    policy = BatchedPolicy(model, torch.device("cpu"))
    n = 2 * ENVS
    learner = BatchedLearner([problem.make_env() for _ in range(n)], policy, opt,
                             Counters(n_slots=ledger_slots(n, train.rollout)), train, configs["dagger"], run_seed=3,
                             total_episodes=EPISODES)  # fmt: skip
    params = [p for p in model.parameters() if p.requires_grad]
    out = []
    for parts in rollouts:
        batch, frames, state = _concatenated(parts)
        model.train()
        outs, st = [], tuple(state)
        for t in range(frames.shape[0]):
            o, st = policy.forward(frames[t].clone(), st)
            outs.append(o)
            if bool(batch.dones[t].any()):
                st = policy.reset_state(st, batch.dones[t])
        loss, _ = learner.loss(outs, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        clip_grad_inf_norm_(params, train.grad_clip)
        opt.step()
        applied = [torch.zeros(0) if p.grad is None else p.grad.clone() for p in model.parameters()]
        out.append(([p.detach().clone() for p in model.parameters()], applied))
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_two_ranks_stay_identical_and_equal_one_process_on_the_concatenated_batch(tmp_path: Path) -> None:
    runs, trace = tmp_path / "runs", tmp_path / "trace"
    trace.mkdir()
    mp.start_processes(_rank_main, args=(_free_port(), runs, trace), nprocs=2, start_method="spawn")
    updates = sorted(int(p.stem.split("-u")[1]) for p in trace.glob("r0-u*.pt"))
    assert updates == list(range(len(updates))) and len(updates) >= 6  # update 0: the starting weights
    load = lambda r, u: torch.load(trace / f"r{r}-u{u:03d}.pt", weights_only=True)  # noqa: E731
    same = lambda xs, ys: all(torch.equal(a, b) for a, b in zip(xs, ys, strict=True))  # noqa: E731
    close = lambda xs, ys: all(torch.allclose(a, b, rtol=1e-4, atol=1e-6) for a, b in zip(xs, ys, strict=True))  # noqa: E731
    for u in updates:  # bit-identical on both ranks, at the start and after every update
        (w0, g0, _), (w1, g1, _) = load(0, u), load(1, u)
        assert same(w0, w1) and same(g0, g1), f"update {u}"
    rollouts = [[x for x in (load(0, u)[2], load(1, u)[2]) if x is not None] for u in updates[1:]]
    assert all(len(r) == 2 for r in rollouts[:3])  # both ranks' environments in the batch
    reference = _reference(_configs(runs), load(0, 0)[0], rollouts)
    clipped = 0
    for u, (ref_w, ref_g) in enumerate(reference, start=1):
        w, g, _ = load(0, u)
        assert close(g, ref_g), f"gradient of update {u}"
        assert close(w, ref_w), f"weights after update {u}"
        clipped += max(x.abs().max().item() for x in g if x.numel()) >= 0.3 - 1e-6
    assert 0 < clipped < len(reference)  # both cases were exercised
    assert any(bool(r["took"].any()) for parts in rollouts for r in parts)  # expert steps were in some batches
    assert not same(load(0, 0)[0], load(0, updates[-1])[0])  # it learned
    ck = load_checkpoint(runs / "sync")
    assert ck["counters"]["episodes"] == EPISODES and ck["counters"]["updates"] == len(reference)
    ranks = ck["distributed"]
    assert (ranks["world_size"], ranks["base"], ranks["rank_episodes"]) == (2, 0, [6, 6])
    assert [x["pending_episodes"] for x in ranks["rank_ledgers"]] == [[], []]
