"""Joint distributions, A3C log-probabilities, entropies and shared-seed sampling, against hand-worked numbers."""

from __future__ import annotations

import math

import pytest
import torch

from colman.config import ModelConfig
from colman.policies import (
    PolicyOutput,
    agent_sample,
    build_model,
    draw_component,
    entropy,
    joint_log_prob,
    joint_probs,
    log_prob,
    marginals,
    sample,
    shared_seed,
)

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def _hand_sync() -> PolicyOutput:
    """alpha = (.25, .75); agent 1: pi_0 = (.5, .5), pi_1 = (.9, .1); agent 2: pi_0 = (.2, .8), pi_1 = (.6, .4)."""
    log_alpha = torch.tensor([[0.25, 0.75]]).log()
    pi = torch.tensor([[[[0.5, 0.5], [0.9, 0.1]], [[0.2, 0.8], [0.6, 0.4]]]])  # [B=1, A=2, m=2, n=2]
    return PolicyOutput("sync", torch.zeros(1, 2), (), log_alpha=log_alpha, log_pi=pi.log())


def test_sync_joint_marginals_entropy_by_hand() -> None:
    out = _hand_sync()
    # .25 * outer((.5,.5),(.2,.8)) + .75 * outer((.9,.1),(.6,.4))
    assert torch.allclose(joint_probs(out)[0], torch.tensor([[0.43, 0.37], [0.07, 0.13]]), atol=1e-6)
    assert torch.allclose(marginals(out)[0], torch.tensor([[0.8, 0.2], [0.5, 0.5]]), atol=1e-6)
    h1 = -(0.8 * math.log(0.8) + 0.2 * math.log(0.2))
    assert torch.allclose(entropy(out)[0], torch.tensor([h1, math.log(2)]), atol=1e-6)
    actions = torch.tensor([[0, 1]])
    lp = log_prob(out, actions, torch.tensor([1]))  # log alpha_j + log pi_j^i(a_i), j = 1
    assert torch.allclose(lp[0], torch.tensor([math.log(0.75 * 0.9), math.log(0.75 * 0.4)]), atol=1e-6)
    assert torch.allclose(joint_log_prob(out, actions), torch.tensor([math.log(0.37)]), atol=1e-6)
    with pytest.raises(ValueError, match="component"):
        log_prob(out, actions)


def test_central_quantities_by_hand() -> None:
    p = torch.tensor([[[0.1, 0.2], [0.3, 0.4]]])
    out = PolicyOutput("central", torch.zeros(1, 2), (), log_joint=p.log(), shared_critic=True)
    assert torch.allclose(marginals(out)[0], torch.tensor([[0.3, 0.7], [0.4, 0.6]]), atol=1e-6)
    lp = log_prob(out, torch.tensor([[1, 0]]))
    assert torch.allclose(lp, torch.full((1, 2), math.log(0.3)), atol=1e-6)  # the joint log-prob, in each slot


def test_shared_seed_is_the_sum_and_both_agents_draw_the_same_component() -> None:
    assert shared_seed([3, 4]) == 7 and shared_seed(torch.tensor([2**61, 2**61])) == 0
    torch.manual_seed(0)
    log_alpha = torch.log_softmax(torch.randn(4, 3), -1)
    out = PolicyOutput(
        "sync", torch.zeros(4, 2), (), log_alpha=log_alpha, log_pi=torch.log_softmax(torch.randn(4, 2, 3, 5), -1)
    )
    seen = set()
    for seed in range(40):
        g0, g1 = torch.Generator().manual_seed(1000 + seed), torch.Generator().manual_seed(5 * seed + 7)
        _, j0 = agent_sample(out, 0, seed, g0)  # each agent on its own generator ...
        _, j1 = agent_sample(out, 1, seed, g1)
        assert torch.equal(j0, j1)  # ... agrees on j through the shared seed alone
        seen.update(j0.tolist())
    assert seen == {0, 1, 2}


def test_component_frequencies_follow_alpha() -> None:
    log_alpha = torch.tensor([[0.3, 0.7]]).log()
    draws = torch.cat([draw_component(log_alpha, s) for s in range(4000)])
    assert abs(draws.float().mean().item() - 0.7) < 0.03


def test_sample_and_greedy() -> None:
    out = _hand_sync()
    s = sample(out, torch.Generator().manual_seed(3))
    assert s.actions.shape == (1, 2) and s.component.shape == (1,)
    g = sample(out, greedy=True)
    assert g.component.tolist() == [1] and g.actions.tolist() == [[0, 0]]  # argmax alpha, then argmax pi_1^i
    counts = torch.zeros(2, 2)
    gen = torch.Generator().manual_seed(0)
    for _ in range(3000):
        a = sample(out, gen).actions[0]
        counts[a[0], a[1]] += 1
    assert torch.allclose(counts / 3000, joint_probs(out)[0], atol=0.03)  # samples follow the joint policy


@pytest.mark.parametrize("head", ["marginal", "sync", "central"])
def test_joint_distribution_of_every_head_sums_to_one(head: str) -> None:
    model = build_model(ModelConfig(head=head))
    out = model(torch.randint(0, 256, (3, 2, 84, 84, 3), dtype=torch.uint8))
    assert joint_probs(out).shape == (3, 5, 5)
    assert torch.allclose(joint_probs(out).sum((1, 2)), torch.ones(3), atol=1e-6)
    assert torch.allclose(marginals(out).sum(-1), torch.ones(3, 2), atol=1e-6)
    s = sample(out, torch.Generator().manual_seed(0))
    assert log_prob(out, s.actions, s.component).shape == (3, 2)
    assert entropy(out).shape == (3, 2)


def test_sync_with_one_component_equals_the_marginal_product() -> None:
    torch.manual_seed(0)
    marginal = build_model(ModelConfig(head="marginal", cnn_channels=64))
    sync1 = build_model(ModelConfig(head="sync", mixture=1, cnn_channels=64))
    missing, unexpected = sync1.load_state_dict(marginal.state_dict(), strict=False)
    assert unexpected == [] and all(k.startswith("head.alpha.") for k in missing)
    frames = torch.randint(0, 256, (2, 2, 84, 84, 3), dtype=torch.uint8)
    with torch.no_grad():
        a, b = marginal(frames), sync1(frames)
    assert torch.allclose(b.log_alpha, torch.zeros(2, 1))
    assert torch.allclose(a.log_pi, b.log_pi, atol=1e-6)
    pi = b.log_pi[:, :, 0].exp()
    outer = pi[:, 0, :, None] * pi[:, 1, None, :]
    assert torch.allclose(joint_probs(b), outer, atol=1e-6) and torch.allclose(joint_probs(a), outer, atol=1e-6)
    actions = torch.tensor([[1, 4], [3, 0]])
    assert torch.allclose(log_prob(b, actions, torch.zeros(2, dtype=torch.long)), log_prob(a, actions), atol=1e-6)
