"""Two gloo ranks on localhost (spawned processes): identical weights after every update, and the same weights as a
single process that applies, per update, the mean gradient of both ranks' rollouts (the concatenated batch).

The reference below uses only the trainer's Worker and plain torch: the rollouts of rank r are episodes r, r+2,
r+4, ... (what each rank plays), one per update and stream, and the update is Adam on the mean gradient of the
update's rollouts, clipped after averaging. By linearity that mean gradient is the gradient of the mean rollout loss.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.multiprocessing as mp

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.rl.checkpoint import load_checkpoint
from colman.rl.problems import Problem
from colman.rl.shared_optim import SharedAdam, trainable_parameters
from colman.rl.worker import Worker

EPISODES = 8


def _configs(runs: Path) -> dict:
    return TrainSettings.from_configs(
        {
            "run": RunConfig(name="sync", runs_dir=str(runs), seed=3),
            "sim": SimConfig(),
            "task": TaskConfig(),
            "model": ModelConfig(),
            # clip 0.3: the mean gradient is clipped in some updates and not in others
            "train": A3CConfig(
                problem="toy",
                episodes=EPISODES,
                rollout=10,
                lr=1e-3,
                grad_clip=0.3,
                serial=True,
                val_every=0,
                log_every=2,
                checkpoint_every=100,
                distributed=True,
            ),  # fmt: skip
            # a short warm start: rollouts with expert steps (imitation only) and without (A3C + imitation)
            "dagger": DaggerConfig(warm_episodes=4),
            "emissions": EmissionsConfig(emissions=False),
        }
    )


def _rank_main(rank: int, port: int, runs: Path, trace: Path) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port), COLMAN_DIST_BACKEND="gloo")  # fmt: skip
    torch.set_num_threads(1)
    from colman.rl.distributed import run_distributed

    def on_update(update: int, model: torch.nn.Module) -> None:  # the weights, and the gradient that was applied
        grads = [torch.zeros(0) if p.grad is None else p.grad.clone() for p in model.parameters()]
        torch.save([[p.detach().clone() for p in model.parameters()], grads], trace / f"r{rank}-u{update:03d}.pt")

    run_distributed(_configs(runs), progress=False, on_update=on_update)


class _Ready:
    """The worker's optimiser stand-in: its step() marks the rollout's gradient as pushed."""

    ready = False

    def step(self) -> None:
        self.ready = True


class _Stream:
    """Episodes r, r + 2, r + 4, ... (rank r's share of a 2-rank run)."""

    def __init__(self, r: int) -> None:
        self.r, self.j = r, 0

    def claim(self, total: int, slot: int = 0) -> int | None:
        e = self.r + 2 * self.j
        if e >= total:
            return None
        self.j += 1
        return e

    def complete(self, agent_steps: int, slot: int = 0) -> int:
        return 0

    def add_update(self) -> int:
        return 0


def _reference(
    configs: TrainSettings, start: list[torch.Tensor]
) -> list[tuple[list[torch.Tensor], list[torch.Tensor]]]:
    train, problem = configs["train"], Problem("toy", configs)
    model = problem.build_model()
    with torch.no_grad():
        for p, t in zip(model.parameters(), start, strict=True):
            p.copy_(t)
    params = trainable_parameters(model)
    opt = SharedAdam(params, lr=train.lr)
    ready = _Ready()
    workers = [
        Worker(
            r,
            problem.make_env("train", r),
            problem.policy(problem.build_model()),
            model,
            ready,
            _Stream(r),
            train.replace(grad_clip=0.0),
            configs["dagger"],
            run_seed=3,
            total_episodes=EPISODES,
        )  # fmt: skip
        for r in (0, 1)
    ]
    out, idle = [], set()
    while len(idle) < 2:
        grads = []
        for r, w in enumerate(workers):
            if r in idle:
                continue
            ready.ready = False
            more, _ = w.rollout()
            if not more:
                idle.add(r)
            elif ready.ready:
                grads.append([None if p.grad is None else p.grad.clone() for p in params])
        if not grads:
            continue
        for i, p in enumerate(params):
            got = [g[i] for g in grads if g[i] is not None]
            p.grad = sum(got) / len(grads) if got else None
        torch.nn.utils.clip_grad_norm_(params, train.grad_clip, norm_type=float("inf"))
        opt.step()
        applied = [torch.zeros(0) if p.grad is None else p.grad.clone() for p in model.parameters()]
        out.append(([p.detach().clone() for p in model.parameters()], applied))
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_two_ranks_stay_identical_and_equal_the_concatenated_batch(tmp_path: Path) -> None:
    runs, trace = tmp_path / "runs", tmp_path / "trace"
    trace.mkdir()
    mp.start_processes(_rank_main, args=(_free_port(), runs, trace), nprocs=2, start_method="spawn")
    updates = sorted(int(p.stem.split("-u")[1]) for p in trace.glob("r0-u*.pt"))
    assert updates == list(range(len(updates))) and len(updates) >= 9  # update 0: the starting weights
    load = lambda r, u: torch.load(trace / f"r{r}-u{u:03d}.pt", weights_only=True)  # noqa: E731
    same = lambda xs, ys: all(torch.equal(a, b) for a, b in zip(xs, ys, strict=True))  # noqa: E731
    close = lambda xs, ys: all(torch.allclose(a, b, rtol=1e-5, atol=1e-7) for a, b in zip(xs, ys, strict=True))  # noqa: E731
    for u in updates:  # bit-identical on both ranks, at the start and after every update
        (w0, g0), (w1, g1) = load(0, u), load(1, u)
        assert same(w0, w1) and same(g0, g1), f"update {u}"
    reference = _reference(_configs(runs), load(0, 0)[0])
    assert len(reference) == len(updates) - 1
    clipped = 0
    for u, (ref_w, ref_g) in enumerate(reference, start=1):
        w, g = load(0, u)
        assert close(g, ref_g), f"gradient of update {u}"
        assert close(w, ref_w), f"weights after update {u}"
        clipped += max(x.abs().max().item() for x in g if x.numel()) >= 0.3 - 1e-6
    assert 0 < clipped < len(reference)  # both cases were exercised
    assert not same(load(0, 0)[0], load(0, updates[-1])[0])  # it learned
    ck = load_checkpoint(runs / "sync")
    assert ck["counters"]["episodes"] == EPISODES and ck["counters"]["updates"] == len(reference)
    assert ck["distributed"] == {"world_size": 2, "base": 0, "rank_episodes": [4, 4]}
