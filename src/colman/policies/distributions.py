"""The policy output object and the pure functions the losses and the samplers use on it.

Every head is described by log-probabilities, so one set of functions serves all three:

- decentralised heads (marginal, sync): mixture weights ``log_alpha [B, m]`` and per-agent component policies
  ``log_pi [B, A, m, n]``; the joint policy is sum_j alpha_j pi_j^1 (x) pi_j^2. The marginal head is the m = 1 case
  (log_alpha = 0), so "SYNC with m = 1 equals the marginal product" holds by construction.
- the central head: ``log_joint [B, n, n]`` directly.

A3C quantities (Cordial Sync's choices): the per-agent log-probability of the chosen actions is
log alpha_j + log pi_j^i(a_i) for the sampled component j (marginal: log pi^i(a_i)); the entropy is that of each
agent's marginal sum_j alpha_j pi_j^i. For the central head each agent's slot of ``log_prob`` holds the same joint
log-probability log P(a_1, a_2), and ``values`` holds its single critic in every agent slot
(``shared_critic=True``): train it once, on the summed reward.

Sampling the SYNC component uses a seed shared by the agents (the paper: the sum of the agents' own seeds), so each
agent can draw j locally and both get the same j; ``agent_sample`` is that per-agent draw, ``sample`` runs it for
every agent in one process.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

SEED_MODULUS = 2**62


@dataclass
class PolicyOutput:
    """What a policy forward step returns (B environments, A agents, n actions, m components)."""

    kind: str  # "marginal" | "sync" | "central"
    values: torch.Tensor  # [B, A]
    state: tuple[torch.Tensor, ...]  # pass back to the next forward
    log_alpha: torch.Tensor | None = None  # [B, m] (decentralised heads)
    log_pi: torch.Tensor | None = None  # [B, A, m, n] (decentralised heads)
    log_joint: torch.Tensor | None = None  # [B, n, n] (central head)
    shared_critic: bool = False  # central: one critic, copied into every agent slot of values
    extras: dict[str, torch.Tensor] = field(default_factory=dict)  # belief, talk/reply symbol probs (diagnostics)

    @property
    def batch(self) -> int:
        return self.values.shape[0]

    @property
    def n_agents(self) -> int:
        return self.values.shape[1]


@dataclass
class Sampled:
    actions: torch.Tensor  # [B, A] long
    component: torch.Tensor  # [B] long: the SYNC mixture index j (0 for marginal and central)


def _need_two(out: PolicyOutput) -> None:
    if out.n_agents != 2:
        raise ValueError(f"joint distributions are defined for 2 agents, got {out.n_agents}")


def log_marginals(out: PolicyOutput) -> torch.Tensor:
    """Each agent's marginal policy, log space: ``[B, A, n]``."""
    if out.log_joint is not None:
        _need_two(out)
        return torch.stack([out.log_joint.logsumexp(2), out.log_joint.logsumexp(1)], dim=1)
    assert out.log_alpha is not None and out.log_pi is not None
    return (out.log_alpha[:, None, :, None] + out.log_pi).logsumexp(2)


def marginals(out: PolicyOutput) -> torch.Tensor:
    """Each agent's marginal policy ``[B, A, n]`` (rows sum to 1)."""
    return log_marginals(out).exp()


def joint_log_probs(out: PolicyOutput) -> torch.Tensor:
    """log P(a_1, a_2) for every action pair: ``[B, n, n]``."""
    if out.log_joint is not None:
        return out.log_joint
    _need_two(out)
    assert out.log_alpha is not None and out.log_pi is not None
    la = out.log_alpha[:, :, None, None]
    return (la + out.log_pi[:, 0, :, :, None] + out.log_pi[:, 1, :, None, :]).logsumexp(1)


def joint_probs(out: PolicyOutput) -> torch.Tensor:
    """The joint action distribution ``[B, n, n]`` (sums to 1 over the last two axes)."""
    return joint_log_probs(out).exp()


def joint_log_prob(out: PolicyOutput, actions: torch.Tensor) -> torch.Tensor:
    """log P_joint(a_1, a_2) of given pairs ``actions [B, 2]`` -> ``[B]`` (the DAgger imitation loss uses it)."""
    lj = joint_log_probs(out)
    b = torch.arange(lj.shape[0], device=lj.device)
    return lj[b, actions[:, 0], actions[:, 1]]


def log_prob(out: PolicyOutput, actions: torch.Tensor, component: torch.Tensor | None = None) -> torch.Tensor:
    """Per-agent log-probability of the chosen actions as A3C uses it: ``[B, A]``.

    sync: log alpha_j + log pi_j^i(a_i) for the sampled component j (``component [B]``, required when m > 1);
    marginal: log pi^i(a_i); central: log P(a_1, a_2) in each agent's slot.
    """
    if out.log_joint is not None:
        return joint_log_prob(out, actions).unsqueeze(1).expand(-1, out.n_agents)
    assert out.log_alpha is not None and out.log_pi is not None
    bsz, a, m, _ = out.log_pi.shape
    if component is None:
        if m > 1:
            raise ValueError("log_prob of a SYNC output needs the sampled component j")
        component = torch.zeros(bsz, dtype=torch.long, device=out.log_pi.device)
    b = torch.arange(bsz, device=out.log_pi.device)
    lpi = out.log_pi[b, :, component]  # [B, A, n]
    chosen = lpi.gather(2, actions.long().unsqueeze(2)).squeeze(2)
    return out.log_alpha[b, component].unsqueeze(1) + chosen


def entropy(out: PolicyOutput) -> torch.Tensor:
    """Entropy of each agent's marginal policy ``[B, A]`` (Cordial Sync's coordination_use_marginal_entropy)."""
    lm = log_marginals(out)
    return -(lm.exp() * lm).sum(-1)


def joint_entropy(out: PolicyOutput) -> torch.Tensor:
    """Entropy of the joint policy ``[B]`` (the central model's own entropy)."""
    lj = joint_log_probs(out).flatten(1)
    return -(lj.exp() * lj).sum(-1)


# ---- diagnostics of a two-agent joint distribution (numpy, float64) ----
def invalid_prob_mass(joint: np.ndarray, pickup_index: int) -> float:
    """Probability of the joint action pairs where exactly one of two agents picks up."""
    p = np.asarray(joint, dtype=np.float64)
    one = np.zeros(p.shape, dtype=bool)
    one[pickup_index, :] = True
    one[:, pickup_index] = ~one[:, pickup_index]
    return float(p[one].sum())


def dist_to_low_rank(joint: np.ndarray) -> float:
    """L1 distance between a 2-agent joint distribution and the product of its marginals (TVD is half of it)."""
    p = np.asarray(joint, dtype=np.float64)
    return float(np.abs(p - np.outer(p.sum(axis=1), p.sum(axis=0))).sum())


# ---- sampling ------------------------------------------------------------------------------------------------------
def shared_seed(agent_seeds: list[int] | torch.Tensor) -> int:
    """The seed both agents use for the SYNC component: the sum of their own seeds (the paper's rule)."""
    return int(sum(int(s) for s in agent_seeds)) % SEED_MODULUS


def draw_component(log_alpha: torch.Tensor, seed: int) -> torch.Tensor:
    """j ~ alpha for each batch row, from a generator seeded with ``seed`` only: ``[B]`` long.

    An agent that knows alpha (computable locally from the replies it has) and the shared seed gets the same j as
    every other agent: inverse-CDF sampling of one uniform per row, drawn on the CPU so devices never disagree.
    """
    g = torch.Generator(device="cpu").manual_seed(int(seed))
    u = torch.rand(log_alpha.shape[0], 1, generator=g, dtype=torch.float64)
    cdf = log_alpha.detach().double().cpu().exp().cumsum(-1)
    j = torch.searchsorted(cdf, u * cdf[:, -1:], right=True).squeeze(1).clamp_(max=log_alpha.shape[1] - 1)
    return j.to(log_alpha.device)


def _categorical(logp: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    probs = logp.detach().exp()
    if generator is not None and generator.device != probs.device:
        probs = probs.to(generator.device)
    return torch.multinomial(probs, 1, generator=generator).squeeze(1).to(logp.device)


def agent_sample(
    out: PolicyOutput,
    agent: int,
    seed: int,
    generator: torch.Generator | None = None,
    greedy: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One agent's own draw: (action ``[B]``, component ``[B]``). j comes from the shared ``seed``; the action from
    the agent's own ``generator``. Greedy: j = argmax alpha, a_i = argmax pi_j^i."""
    if out.log_pi is None or out.log_alpha is None:
        raise ValueError("the central head has no per-agent policy; use sample()")
    b = torch.arange(out.batch, device=out.log_pi.device)
    if greedy:
        j = out.log_alpha.argmax(-1)
        return out.log_pi[b, agent, j].argmax(-1), j
    m = out.log_alpha.shape[1]
    j = draw_component(out.log_alpha, seed) if m > 1 else torch.zeros_like(b)
    return _categorical(out.log_pi[b, agent, j], generator), j


def sample(out: PolicyOutput, generator: torch.Generator | None = None, greedy: bool = False) -> Sampled:
    """Actions ``[B, A]`` and component ``[B]``; greedy = argmax (evaluation).

    Decentralised heads: each agent draws its own seed from ``generator``; j uses their sum, drawn per agent (and
    checked to agree), then each agent samples from its j-th policy. Central: one draw from the joint.
    """
    if out.log_joint is not None:
        n = out.log_joint.shape[-1]
        flat = out.log_joint.flatten(1)
        idx = flat.argmax(-1) if greedy else _categorical(flat, generator)
        zero = torch.zeros_like(idx)
        return Sampled(torch.stack([idx // n, idx % n], dim=1), zero)
    a = out.n_agents
    seeds = torch.randint(0, 2**31 - 1, (a,), generator=generator, device=generator.device if generator else "cpu")
    seed = shared_seed(seeds)
    actions, comps = [], []
    for i in range(a):
        act, j = agent_sample(out, i, seed, generator, greedy)
        actions.append(act)
        comps.append(j)
    if any(not torch.equal(comps[0], c) for c in comps[1:]):
        raise RuntimeError("agents drew different SYNC components from the shared seed (a bug)")
    return Sampled(torch.stack(actions, dim=1), comps[0])
