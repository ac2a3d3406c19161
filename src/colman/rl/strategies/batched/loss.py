"""The learner's loss: one rollout of N environments, ``[T, N]``, as the sum of the paper's per-rollout losses.

Each environment's rollout is cut at episode ends into *segments*; a segment's loss is the A3C + DAgger loss of a
rollout as Cordial Sync's worker computes it (:mod:`colman.rl.maths.losses`: A3C with n-step/GAE returns, entropy
and value, averaged over the segment's steps, only on segments without expert steps; the imitation loss averaged
over the steps that have an expert pair), and the batch's loss is their sum, computed at once over ``[T, N]``
with per-step weights (1 / the segment's length, 0 where the A3C term does not apply). The hogwild worker's
rollout is one segment (:mod:`colman.rl.strategies.hogwild.pool`). The rollout that records a :class:`Batch` is
:meth:`colman.rl.strategies.batched.learner.BatchedLearner.rollout`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from colman.config import A3CConfig, DaggerConfig
from colman.rl.maths.losses import A3CStepTerms, a3c_step_terms, expert_log_probs, ppo_policy_gain
from colman.rl.maths.returns import discounted_returns, gae_advantages
from colman.rl.strategies.batched.policy import BatchedPolicy


@dataclass
class Batch:
    """What one rollout recorded, ``[T, N, ...]`` (kept for tests and debugging with ``record=True``)."""

    frames: list[np.ndarray]  # T arrays [N, A, H, W, 3]: the frames each step's forward saw
    start_state: tuple[torch.Tensor, ...]  # the (detached) state at the rollout's start
    actions: torch.Tensor  # [T, N, A] taken (expert steps: the expert's)
    components: torch.Tensor  # [T, N]
    rewards: torch.Tensor  # [T, N, K]
    dones: torch.Tensor  # [T, N] bool
    experts: torch.Tensor  # [T, N, A]
    has_expert: torch.Tensor  # [T, N] bool (imitation applies on this step)
    took: torch.Tensor  # [T, N] bool (the expert's action was taken)
    segment: torch.Tensor  # [T, N] long: segment index, -1 where the environment had no episode
    episodes: list[int]  # segment -> its episode
    bootstrap: torch.Tensor  # [N, K] V after the last step
    loss: float = 0.0

    def columns(self, cols: torch.Tensor) -> Batch:
        """The batch of the environments ``cols`` (sorted indices): what one PPO minibatch trains on. Segment
        indices stay the batch's (each segment lies in one environment's column)."""
        c = cols.tolist()
        return Batch(
            [f[c] for f in self.frames], tuple(s[cols.to(s.device)] for s in self.start_state), self.actions[:, cols],
            self.components[:, cols], self.rewards[:, cols], self.dones[:, cols], self.experts[:, cols],
            self.has_expert[:, cols], self.took[:, cols], self.segment[:, cols], self.episodes, self.bootstrap[cols],
        )  # fmt: skip


class Records:
    """The per-step records of the learner's rollout in progress, ``[T, N, ...]`` (what its :class:`Batch` holds)."""

    def __init__(self, t_max: int, n: int, a: int) -> None:
        self.actions = torch.zeros(t_max, n, a, dtype=torch.long)
        self.components = torch.zeros(t_max, n, dtype=torch.long)
        self.experts = torch.zeros(t_max, n, a, dtype=torch.long)
        self.has_expert = torch.zeros(t_max, n, dtype=torch.bool)
        self.took = torch.zeros(t_max, n, dtype=torch.bool)
        self.dones = torch.zeros(t_max, n, dtype=torch.bool)
        self.segment = torch.full((t_max, n), -1, dtype=torch.long)
        self.zeroed = torch.zeros(t_max, n, dtype=torch.bool)  # state rows zeroed after the step (a replay's resets)
        self.raw_rewards = np.zeros((t_max, n, a), dtype=np.float32)
        self.seg_of = [-1] * n  # each environment's current segment
        self.seg_episode: list[int] = []

    def trim(self, steps: int) -> None:
        """Keep the first ``steps`` steps (an episodic rollout that ended with its episode)."""
        for name in ("actions", "components", "experts", "has_expert", "took", "dones", "segment", "zeroed"):
            setattr(self, name, getattr(self, name)[:steps])
        self.raw_rewards = self.raw_rewards[:steps]


@dataclass
class PPOTargets:
    """What ``--algo ppo`` holds fixed over its passes on a rollout, ``[T, N, K]``: the collection's log-probs of
    the actions taken, the GAE advantages and the returns (from the collection's values, as A3C's are)."""

    old_log_probs: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    clip: float

    def columns(self, cols: torch.Tensor) -> PPOTargets:
        c = cols.to(self.advantages.device)
        return PPOTargets(self.old_log_probs[:, c], self.advantages[:, c], self.returns[:, c], self.clip)


@torch.no_grad()
def ppo_targets(model: BatchedPolicy, outs: list[Any], b: Batch, train: A3CConfig) -> PPOTargets:
    """The rollout's fixed PPO targets from the collection's forwards ``outs`` (the same returns and advantages
    as :func:`colman.rl.maths.losses.a3c_step_terms` computes)."""
    dev = outs[0].values.device
    lp, _, val, _ = model.terms(outs, b.actions, b.components, False)
    ends = (b.dones | (b.segment < 0)).to(dev)
    rewards, boot = b.rewards.to(dev), b.bootstrap.to(dev)
    returns = discounted_returns(rewards, boot, train.gamma, ends)
    adv = gae_advantages(rewards, val, boot, train.gamma, train.gae_lambda, ends)
    return PPOTargets(lp, adv, returns, train.ppo_clip)


def batch_loss(
    model: BatchedPolicy, outs: list[Any], b: Batch, train: A3CConfig, dagger: DaggerConfig,
    ppo: PPOTargets | None = None, *, leave_out_a3c: bool = False,
) -> tuple[torch.Tensor | None, dict[int, dict[str, float]]]:  # fmt: skip
    """The batch's loss (the sum of its segments' rollout losses) and each segment's logged parts; None when no
    term applies.

    ``outs``: the T forwards of the rollout (with their graph); the parts per segment are detached floats, by
    segment index (a segment whose steps were all struck, its episode running again, is left out). With ``ppo``
    (``--algo ppo``) the policy term is PPO's clipped surrogate and the value term regresses the fixed returns;
    the weights, the entropy and the imitation terms are A3C's. A segment the A3C loss does not apply to weighs its
    A3C terms 0; with ``leave_out_a3c`` (the hogwild worker, one segment per rollout) a batch without any segment
    it applies to has no A3C terms at all, as in the reference's worker: no gradient reaches the critic, where a
    zero gradient would still step its Adam moments."""
    dev = outs[0].values.device
    valid = b.segment >= 0
    n_seg = len(b.episodes)
    if n_seg == 0:
        return None, {}
    seg = b.segment.clamp(min=0)

    def per_seg(x: torch.Tensor) -> torch.Tensor:  # sum of [T, N] values over each segment
        return torch.zeros(n_seg, dtype=x.dtype, device=x.device).index_add_(
            0, seg[valid].to(x.device), x[valid.to(x.device)]
        )

    length = per_seg(valid.float())
    took_seg = per_seg(b.took.float()) > 0
    a3c_seg = ~took_seg if not dagger.a3c_on_expert_rollouts else torch.ones_like(took_seg)
    w_a3c = torch.where(valid, (a3c_seg.float() / length.clamp(min=1))[seg], 0.0).to(dev)
    n_imit = per_seg(b.has_expert.float())
    w_imit = torch.where(b.has_expert, (1.0 / n_imit.clamp(min=1))[seg], 0.0).to(dev)
    use_joint = bool(b.has_expert.any())
    lp, ent, val, jl = model.terms(outs, b.actions, b.components, use_joint)
    # a step after which the episode ended, or after which the environment had no episode, bootstraps nothing
    ends = (b.dones | ~valid).to(dev)
    if ppo is None:
        terms = a3c_step_terms(
            lp, ent, val, b.rewards.to(dev), b.bootstrap.to(dev), gamma=train.gamma,
            gae_lambda=train.gae_lambda, dones=ends,
        )  # fmt: skip
    else:
        gain = ppo_policy_gain(lp, ppo.old_log_probs, ppo.advantages, ppo.clip)
        terms = A3CStepTerms(policy_gain=gain, half_sq_error=0.5 * (ppo.returns - val).pow(2), entropy=ent)
    total: torch.Tensor | None = None
    parts: dict[str, torch.Tensor] = {}
    if not leave_out_a3c or bool(a3c_seg.any()):
        policy = -terms.policy_gain.sum(-1) * w_a3c
        value = train.value_coef * terms.half_sq_error.sum(-1) * w_a3c
        entropy = -train.entropy_coef * terms.entropy.sum(-1) * w_a3c
        total = policy.sum() + value.sum() + entropy.sum()
        parts = {"policy": policy, "value": value, "entropy": entropy}
    coef = dagger.imitation_coef
    if use_joint and coef > 0.0:
        assert jl is not None
        t, n = b.segment.shape
        picked = expert_log_probs(jl.reshape(t * n, *jl.shape[2:]), b.experts.reshape(t * n, -1).to(dev))
        imitation = -picked.view(t, n) * w_imit
        total = coef * imitation.sum() if total is None else total + coef * imitation.sum()
        parts["imitation"] = imitation
    sums = {k: per_seg(v.detach().cpu()).tolist() for k, v in parts.items()}
    out: dict[int, dict[str, float]] = {}
    for s in range(n_seg):
        if length[s] == 0:  # all its steps struck (its episode runs again, _rerun): nothing to log
            continue
        row: dict[str, float] = {}
        if bool(a3c_seg[s]):
            row.update({k: sums[k][s] for k in ("policy", "value", "entropy")})
        if "imitation" in sums and n_imit[s] > 0:
            row["imitation"] = sums["imitation"][s]
        if row:
            row["total"] = sum(row[k] for k in ("policy", "value", "entropy") if k in row) + coef * row.get(
                "imitation", 0.0
            )
        out[s] = row
    return total, out
