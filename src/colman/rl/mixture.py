"""Policy quantities of a mixture-of-marginals joint policy (SYNC; m = 1 is the marginal head), for batch 1.

``log_alpha`` [m] are the mixture log-weights, ``log_pi`` [A, m, n] the per-agent, per-component log-policies.
Sampling follows the paper: one component j is drawn from alpha with a generator both agents share (the same
seed), then each agent draws its action from its j-th policy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from colman.rl.losses import sync_joint_log_probs, sync_log_prob, sync_marginal_entropy


@dataclass
class MixtureOutput:
    log_alpha: Tensor  # [m]
    log_pi: Tensor  # [A, m, n]
    values: Tensor  # [A]


class MixturePolicyMixin:
    """The sampling / log-prob / entropy / joint methods of a PolicyAdapter for :class:`MixtureOutput`."""

    def sample(self, out: MixtureOutput, generator: torch.Generator) -> tuple[list[int], int | None]:
        with torch.no_grad():
            j = int(torch.multinomial(out.log_alpha.exp(), 1, generator=generator))
            probs = out.log_pi[:, j].exp()
            actions = torch.multinomial(probs, 1, generator=generator).squeeze(-1)
        return [int(a) for a in actions], j

    def greedy(self, out: MixtureOutput) -> list[int]:
        joint = self.joint_log_probs(out)
        idx = int(joint.argmax())
        n = joint.shape[-1]
        return [idx // n, idx % n]

    def log_prob(self, out: MixtureOutput, actions: Sequence[int], component: int | None) -> Tensor:
        j = torch.tensor([component or 0])
        return sync_log_prob(out.log_alpha[None], out.log_pi[None], j, torch.tensor([list(actions)]))[0]

    def entropy(self, out: MixtureOutput) -> Tensor:
        return sync_marginal_entropy(out.log_alpha[None], out.log_pi[None])[0]

    def values(self, out: MixtureOutput) -> Tensor:
        return out.values

    def agent_rewards(self, rewards: Sequence[float]) -> Tensor:
        return torch.as_tensor(list(rewards), dtype=torch.float32)

    def joint_log_probs(self, out: MixtureOutput) -> Tensor:
        return sync_joint_log_probs(out.log_alpha[None], out.log_pi[None])[0]
