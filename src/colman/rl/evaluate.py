"""Score a policy on fixed evaluation episodes (validation during training, ``colman eval --checkpoint``).

No learning and no expert: the policy acts alone, sampling from its joint policy with a generator seeded per
episode (deterministic, so two runs of the same checkpoint give the same numbers), or greedily.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from colman.rl.adapters import PolicyAdapter, TrainEnv


def run_episode(env: TrainEnv, policy: PolicyAdapter, key: Any, *, seed: int, greedy: bool = False) -> dict[str, float]:
    """One evaluation episode; returns the env's episode metrics."""
    gen = torch.Generator().manual_seed(seed)
    frames = env.reset_eval(key)
    state = policy.initial_state()
    policy.model.eval()
    with torch.no_grad():
        while True:
            out, state = policy.forward(frames, state)
            actions = policy.greedy(out) if greedy else policy.sample(out, gen)[0]
            frames, _, done, info = env.step(actions)
            if done:
                return dict(info)


def run_episodes(
    env: TrainEnv,
    policy: PolicyAdapter,
    keys: Sequence[Any],
    *,
    greedy: bool = False,
    seed: int = 0,
    on_episode: Callable[[int, dict[str, float]], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> list[dict[str, float]]:
    """Evaluate on every key in order; ``on_episode(i, metrics)`` after each (progress bars)."""
    rows: list[dict[str, float]] = []
    for i, key in enumerate(keys):
        if should_stop is not None and should_stop():
            break
        m = run_episode(env, policy, key, seed=seed * 100_003 + i, greedy=greedy)
        rows.append(m)
        if on_episode is not None:
            on_episode(i, m)
    return rows


def mean_metrics(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    """Mean of every numeric key over episodes (keys missing from some rows average over the rest)."""
    sums: dict[str, float] = {}
    counts: dict[str, int] = {}
    for r in rows:
        for k, v in r.items():
            if isinstance(v, bool | int | float):
                sums[k] = sums.get(k, 0.0) + float(v)
                counts[k] = counts.get(k, 0) + 1
    return {k: sums[k] / counts[k] for k in sums}
