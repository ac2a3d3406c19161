"""Score a policy on fixed evaluation episodes (validation during training, ``colman eval --checkpoint``).

No learning and no expert: the policy acts alone, sampling from its joint policy with a generator seeded per
episode (deterministic, so two runs of the same checkpoint give the same numbers), or greedily. Each episode's
metrics include the joint-policy diagnostics (invalid probability mass, distance to rank one) as step means.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from colman.rl.adapters import PolicyAdapter, TrainEnv


class JointDiagnostics:
    """The joint-policy diagnostics (docs/eval.md) over one episode: the means over its joint steps of the
    invalid probability mass (exactly one agent picks up) and of the L1 distance to the product of the marginals."""

    def __init__(self, pickup_index: int) -> None:
        self.pickup = pickup_index
        self.invalid = 0.0
        self.low_rank = 0.0
        self.steps = 0

    def add(self, joint_log_probs: torch.Tensor) -> None:
        """One step's joint policy, log space, ``[n, n]``."""
        from colman.tasks.metrics import dist_to_low_rank, invalid_prob_mass

        p = joint_log_probs.detach().double().exp().cpu().numpy()
        self.invalid += invalid_prob_mass(p, self.pickup)
        self.low_rank += dist_to_low_rank(p)
        self.steps += 1

    def metrics(self) -> dict[str, float]:
        if self.steps == 0:
            return {}
        return {"invalid_prob_mass": self.invalid / self.steps, "dist_to_low_rank": self.low_rank / self.steps}


def diagnostics_for(env: Any, policy: Any) -> JointDiagnostics | None:
    """Diagnostics when the env says which action is Pickup and the policy has a two-agent joint distribution."""
    pickup = getattr(env, "pickup_index", None)
    if pickup is None or getattr(env, "n_agents", 2) != 2 or not hasattr(policy, "joint_log_probs"):
        return None
    return JointDiagnostics(int(pickup))


def run_episode(env: TrainEnv, policy: PolicyAdapter, key: Any, *, seed: int, greedy: bool = False) -> dict[str, float]:
    """One evaluation episode; returns the env's episode metrics (plus the joint-policy diagnostics)."""
    gen = torch.Generator().manual_seed(seed)
    frames = env.reset_eval(key)
    state = policy.initial_state()
    policy.model.eval()
    diag = diagnostics_for(env, policy)
    with torch.no_grad():
        while True:
            out, state = policy.forward(frames, state)
            if diag is not None:
                diag.add(policy.joint_log_probs(out))
            actions = policy.greedy(out) if greedy else policy.sample(out, gen)[0]
            frames, _, done, info = env.step(actions)
            if done:
                return {**dict(info), **(diag.metrics() if diag is not None else {})}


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
