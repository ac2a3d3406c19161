"""The model-alone ceilings of bench/train.py: the CNN+SYNC model's forward+backward over a rollout of 50 joint
steps, at batch 1 on one thread (one hogwild worker's model work), in N processes at once, and batched over N
environments (the batched learner's model work; also another model, on CUDA, for bench/gpu_check.py)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
import torch.multiprocessing as mp

from colman.config import ModelConfig
from colman.policies.registry import build_model
from colman.rl.strategies.batched.policy import BatchedPolicy

ROLLOUT = 50
CEILING_ROLLOUTS = 4


def _ceiling_rollout() -> Any:
    torch.set_num_threads(1)
    model = BatchedPolicy(build_model(ModelConfig(encoder="cnn", head="sync")), torch.device("cpu"))
    frames = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (1, 2, 84, 84, 3), dtype=np.uint8))
    gen = torch.Generator().manual_seed(0)

    def rollout() -> None:  # the hogwild worker's: the learner on one environment
        state = model.initial_state(1)
        outs, acts, comps = [], [], []
        for _ in range(ROLLOUT):
            out, state = model.forward(frames, state)
            a, j = model.sample(out, gen)
            outs.append(out), acts.append(a), comps.append(j)
        lp, ent, val, _ = model.terms(outs, torch.stack(acts), torch.stack(comps), False)
        model.model.zero_grad()
        (lp.sum() + val.sum() + ent.sum()).backward()

    return rollout


def ceiling(rollouts: int = CEILING_ROLLOUTS) -> tuple[float, float]:
    """(mean, best) agent-steps/s of the model's forward+backward on one thread."""
    rollout = _ceiling_rollout()
    rollout()
    times = []
    for _ in range(rollouts):
        t0 = time.perf_counter()
        rollout()
        times.append(time.perf_counter() - t0)
    return 2 * ROLLOUT * len(times) / sum(times), 2 * ROLLOUT / min(times)


def _ceiling_child(barrier: Any, q: Any, rollouts: int) -> None:
    rollout = _ceiling_rollout()
    rollout()
    barrier.wait()
    t0 = time.perf_counter()
    for _ in range(rollouts):
        rollout()
    q.put(2 * ROLLOUT * rollouts / (time.perf_counter() - t0))


def ceiling_concurrent(n: int, rollouts: int = CEILING_ROLLOUTS) -> float:
    """Summed agent-steps/s of ``n`` processes running the ceiling loop at the same time (one thread each)."""
    ctx = mp.get_context("spawn")
    barrier, q = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_ceiling_child, args=(barrier, q, rollouts)) for _ in range(n)]
    for p in procs:
        p.start()
    rates = [q.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def batched_ceiling_rollout(
    n: int,
    amp: bool = False,
    *,
    model: ModelConfig | None = None,
    device: str = "cpu",
    fresh: bool = False,
    steps: int = ROLLOUT,
) -> Callable[[], None]:
    """One rollout of the batched model's forward+backward: ``steps`` (50) joint steps of ``n`` environments (``amp``:
    the forward under bfloat16 autocast, as ``--amp``), on a model of its own (``model``: CNN+SYNC by default) on
    ``device``.

    ``fresh``: one byte of the frames changes every step, so an encoder that caches frames it has seen (a frozen
    CLIP) encodes all of them, as it does for the new views of a run; without it every step repeats one frame."""
    from colman.rl.strategies.batched.policy import BatchedPolicy, prepare_model

    dev = torch.device(device)
    net = build_model(model or ModelConfig(encoder="cnn", head="sync"))
    side = getattr(net, "input_size", None) or 84
    policy = BatchedPolicy(prepare_model(net, dev), dev, amp=amp)
    frames = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (n, 2, side, side, 3), dtype=np.uint8))
    frames = frames.to(dev)
    gen = torch.Generator().manual_seed(0)
    calls = [0]

    def rollout() -> None:
        state, outs = policy.initial_state(n), []
        for t in range(steps):
            if fresh:
                frames[:, :, 0, 0, 0] = (calls[0] * steps + t) % 256
                frames[:, :, 0, 0, 1] = (calls[0] * steps + t) // 256 % 256
            out, state = policy.forward(frames, state)
            policy.sample(out, gen)
            outs.append(out)
        calls[0] += 1
        acts = torch.zeros(steps, n, 2, dtype=torch.long)
        lp, ent, val, _ = policy.terms(outs, acts, torch.zeros(steps, n, dtype=torch.long), False)
        policy.model.zero_grad()
        (lp.sum() + ent.sum() + val.sum()).backward()
        if dev.type == "cuda":  # the backward's kernels run after the call returns
            torch.cuda.synchronize(dev)

    return rollout


def batched_ceiling(
    n: int,
    rollouts: int = CEILING_ROLLOUTS,
    amp: bool = False,
    *,
    model: ModelConfig | None = None,
    device: str = "cpu",
    fresh: bool = False,
    steps: int = ROLLOUT,
) -> float:
    """Mean agent-steps/s of :func:`batched_ceiling_rollout` over ``rollouts`` rollouts, after one untimed."""
    rollout = batched_ceiling_rollout(n, amp, model=model, device=device, fresh=fresh, steps=steps)
    rollout()
    t0 = time.perf_counter()
    for _ in range(rollouts):
        rollout()
    return 2 * steps * n * rollouts / (time.perf_counter() - t0)
