"""The joint-policy maths of real model outputs recomputed by brute force, and --no-comm isolation.

Every quantity here is recomputed with plain Python loops over the 25 joint actions (and the m components), not with
the vectorised formulas of colman.policies.distributions, so a broadcasting or axis mistake there shows up.
"""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from colman.config import ModelConfig
from colman.policies import (
    agent_sample,
    build_model,
    entropy,
    joint_entropy,
    joint_log_prob,
    joint_probs,
    log_prob,
    marginals,
    sample,
    shared_seed,
)

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

N = 5


def _random_sync(seed: int, b: int = 3, m: int = 3):
    """A SYNC output with alpha and pi far from uniform (the freshly initialised model's are near uniform)."""
    from colman.policies import PolicyOutput

    g = torch.Generator().manual_seed(seed)
    log_alpha = torch.log_softmax(3 * torch.randn(b, m, generator=g, dtype=torch.float64), -1)
    log_pi = torch.log_softmax(3 * torch.randn(b, 2, m, N, generator=g, dtype=torch.float64), -1)
    return PolicyOutput("sync", torch.zeros(b, 2), (), log_alpha=log_alpha, log_pi=log_pi)


def _brute_joint(out, row: int) -> list[list[float]]:
    alpha = out.log_alpha[row].exp().tolist()
    pi = out.log_pi[row].exp().tolist()  # [A][m][n]
    return [
        [sum(alpha[j] * pi[0][j][a1] * pi[1][j][a2] for j in range(len(alpha))) for a2 in range(N)] for a1 in range(N)
    ]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sync_joint_marginals_entropies_log_probs_by_brute_force(seed: int) -> None:
    out = _random_sync(seed)
    jp, mg, ent, jent = joint_probs(out), marginals(out), entropy(out), joint_entropy(out)
    for row in range(out.batch):
        p = _brute_joint(out, row)
        assert abs(sum(map(sum, p)) - 1.0) < 1e-12
        for a1, a2 in itertools.product(range(N), range(N)):
            assert abs(jp[row, a1, a2].item() - p[a1][a2]) < 1e-12
            pair = torch.tensor([[a1, a2]] * out.batch)
            assert abs(joint_log_prob(out, pair)[row].item() - math.log(p[a1][a2])) < 1e-10
        m1 = [sum(p[a1][a2] for a2 in range(N)) for a1 in range(N)]  # marginals of the joint itself
        m2 = [sum(p[a1][a2] for a1 in range(N)) for a2 in range(N)]
        for i, m in enumerate((m1, m2)):
            assert max(abs(mg[row, i, a].item() - m[a]) for a in range(N)) < 1e-12
            assert abs(ent[row, i].item() + sum(q * math.log(q) for q in m)) < 1e-10
        flat = [q for r in p for q in r]
        assert abs(jent[row].item() + sum(q * math.log(q) for q in flat)) < 1e-10
        alpha = out.log_alpha[row].exp().tolist()
        pi = out.log_pi[row].exp().tolist()
        for j in range(len(alpha)):  # A3C: log alpha_j + log pi_j^i(a_i), for each agent i
            acts = torch.tensor([[1, 3]] * out.batch)
            comp = torch.full((out.batch,), j)
            lp = log_prob(out, acts, comp)[row]
            assert abs(lp[0].item() - math.log(alpha[j] * pi[0][j][1])) < 1e-10
            assert abs(lp[1].item() - math.log(alpha[j] * pi[1][j][3])) < 1e-10


@pytest.mark.parametrize("head", ["marginal", "sync", "central"])
def test_real_model_joint_policy_by_brute_force(head: str) -> None:
    torch.manual_seed(4)
    model = build_model(ModelConfig(head=head, mixture=2))
    with torch.no_grad():
        for name, p in model.named_parameters():  # sharpen the near-uniform initial policies (actor norm 0.01)
            if "actor" in name or name.startswith("head.alpha.4"):
                p.mul_(300.0 if "actor" in name else 4.0)
        out = model(torch.randint(0, 256, (2, 2, 84, 84, 3), dtype=torch.uint8))
    jp = joint_probs(out).double()
    assert torch.allclose(jp.sum((1, 2)), torch.ones(2, dtype=torch.float64), atol=1e-5)
    if head != "central":
        for row in range(2):
            p = torch.tensor(_brute_joint(out, row), dtype=torch.float64)
            assert torch.allclose(jp[row], p, atol=1e-6)
    mg = marginals(out).double()
    assert torch.allclose(mg[:, 0], jp.sum(2), atol=1e-6) and torch.allclose(mg[:, 1], jp.sum(1), atol=1e-6)


def test_both_agents_draw_j_from_the_sum_of_their_seeds() -> None:
    out = _random_sync(7, b=4, m=3)
    g = torch.Generator().manual_seed(11)
    g_copy = torch.Generator().manual_seed(11)
    s = sample(out, g)
    seeds = torch.randint(0, 2**31 - 1, (2,), generator=g_copy)  # what sample() drew for the two agents
    seed = shared_seed(seeds)
    assert seed == int(seeds[0]) + int(seeds[1])
    # each agent, on its own machine with an unrelated generator, gets the same j from the summed seed alone
    _, j0 = agent_sample(out, 0, seed, torch.Generator().manual_seed(123))
    _, j1 = agent_sample(out, 1, seed, torch.Generator().manual_seed(456))
    assert torch.equal(j0, s.component) and torch.equal(j1, s.component)


def test_sampled_pairs_follow_the_brute_force_joint() -> None:
    out = _random_sync(3, b=1, m=2)
    p = torch.tensor(_brute_joint(out, 0))
    g = torch.Generator().manual_seed(0)
    counts = torch.zeros(N, N)
    n = 4000
    for _ in range(n):
        a = sample(out, g).actions[0]
        counts[a[0], a[1]] += 1
    assert (counts / n - p).abs().max() < 0.03


def _agent_outputs(model, frames):
    with torch.no_grad():
        out = model(frames)
        out2 = model(frames, out.state)  # a second step: the recurrent state must not carry the other agent either
    return out, out2


@pytest.mark.parametrize("head", ["marginal", "sync"])
def test_no_comm_blocks_every_path_between_agents(head: str) -> None:
    torch.manual_seed(5)
    frames = torch.randint(0, 256, (1, 2, 84, 84, 3), dtype=torch.uint8)
    changed = frames.clone()
    changed[0, 1] = 255 - changed[0, 1]  # perturb agent 1's view only
    for comm in (False, True):
        torch.manual_seed(6)
        model = build_model(ModelConfig(head=head, comm=comm))
        (a1, a2), (b1, b2) = _agent_outputs(model, frames), _agent_outputs(model, changed)
        same = all(
            torch.equal(x.log_pi[0, 0], y.log_pi[0, 0])
            and torch.equal(x.log_alpha, y.log_alpha)
            and torch.equal(x.values[0, 0], y.values[0, 0])
            and torch.equal(x.state[0][0, 0], y.state[0][0, 0])
            and torch.equal(x.state[1][0, 0], y.state[1][0, 0])
            for x, y in ((a1, b1), (a2, b2))
        )
        assert same is (not comm)  # no-comm: agent 0 sees no trace of agent 1; comm: it does
        assert not torch.equal(a1.log_pi[0, 1], b1.log_pi[0, 1])  # agent 1's own outputs do react
