"""Returns, GAE, the A3C loss terms, SYNC log-probabilities and the imitation log-probabilities against numbers
worked out by hand."""

from __future__ import annotations

import math

import pytest
import torch

from colman.policies.distributions import PolicyOutput, entropy, joint_log_probs, log_prob
from colman.rl.maths.losses import a3c_step_terms, expert_log_probs
from colman.rl.maths.returns import discounted_returns, gae_advantages

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

T = torch.tensor


def close(a, b, tol=1e-6):
    return torch.allclose(torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64), atol=tol)


def test_discounted_returns_with_bootstrap():
    # R2 = 2 + 0.5*4 = 4; R1 = 0 + 0.5*4 = 2; R0 = 1 + 0.5*2 = 2
    r = discounted_returns(T([1.0, 0.0, 2.0]), T(4.0), gamma=0.5)
    assert close(r, [2.0, 2.0, 4.0])


def test_discounted_returns_done_cuts_the_bootstrap():
    # done at t=1: R2 = 4 (own episode), R1 = 0, R0 = 1 + 0.5*0 = 1
    r = discounted_returns(T([1.0, 0.0, 2.0]), T(4.0), gamma=0.5, dones=T([0.0, 1.0, 0.0]))
    assert close(r, [1.0, 0.0, 4.0])


def test_discounted_returns_per_agent_columns():
    rewards = T([[1.0, 0.0], [1.0, -1.0]])
    r = discounted_returns(rewards, T([2.0, 0.0]), gamma=0.5)
    assert close(r, [[2.0, -0.5], [2.0, -1.0]])


def test_gae_by_hand():
    # deltas: 1 + .5*2 - 1 = 1; 0 + .5*3 - 2 = -.5; 2 + .5*4 - 3 = 1 ; gamma*lam = .25
    # A2 = 1; A1 = -.5 + .25*1 = -.25; A0 = 1 + .25*(-.25) = .9375
    a = gae_advantages(T([1.0, 0.0, 2.0]), T([1.0, 2.0, 3.0]), T(4.0), gamma=0.5, lam=0.5)
    assert close(a, [0.9375, -0.25, 1.0])


def test_gae_lambda_one_is_return_minus_value():
    rewards, values = T([1.0, 0.0, 2.0]), T([1.0, 2.0, 3.0])
    a = gae_advantages(rewards, values, T(4.0), gamma=0.5, lam=1.0)
    assert close(a, [1.0, 0.0, 1.0])  # [2, 2, 4] - [1, 2, 3]
    assert close(a, discounted_returns(rewards, T(4.0), 0.5) - values)


def test_gae_done_mask():
    # done at t=0: A0 = r0 - V0 = 1 - 1 = 0; the rest as above with lam .5: A2 = 1, A1 = -.25
    a = gae_advantages(T([1.0, 0.0, 2.0]), T([1.0, 2.0, 3.0]), T(4.0), 0.5, 0.5, dones=T([1.0, 0.0, 0.0]))
    assert close(a, [0.0, -0.25, 1.0])


def _rollout():
    rewards = T([[1.0, 0.0], [1.0, -1.0]])  # [T=2, A=2]
    values = T([[0.5, 0.0], [1.0, 0.0]], requires_grad=True)
    log_probs = T([[-1.0, -0.5], [-2.0, -0.25]], requires_grad=True)
    entropies = T([[1.0, 2.0], [3.0, 4.0]])
    return rewards, values, log_probs, entropies


def _a3c(log_probs, entropies, values, rewards, bootstrap, *, gamma, entropy_coef, value_coef=0.5):
    """A rollout's A3C loss (policy, value, entropy) from its step terms as the learner weighs them: 1 / T a step."""
    terms = a3c_step_terms(log_probs, entropies, values, rewards, bootstrap, gamma=gamma, gae_lambda=1.0)
    steps = rewards.shape[0]
    policy = -(terms.policy_gain.sum(-1) / steps).sum()
    value = (value_coef * terms.half_sq_error.sum(-1) / steps).sum()
    entropy = (-entropy_coef * terms.entropy.sum(-1) / steps).sum()
    return policy, value, entropy


def test_a3c_loss_by_hand():
    rewards, values, log_probs, entropies = _rollout()
    policy, value, entropy = _a3c(log_probs, entropies, values, rewards, T([2.0, 0.0]), gamma=0.5, entropy_coef=0.1)
    # agent 0: R = [2, 2], adv = [1.5, 1.0]; agent 1: R = [-.5, -1], adv = [-.5, -1]
    # value = 0.5 * 0.5 * (2.25 + 1 + .25 + 1) / 2 = 0.5625 (0.25 adv^2 effective, averaged over 2 steps)
    assert close(value, 0.5625)
    # policy = -(-1*1.5 - 2*1 + -.5*-.5 + -.25*-1) / 2 = 1.5
    assert close(policy, 1.5)
    # entropy = -0.1 * (1 + 2 + 3 + 4) / 2 = -0.5
    assert close(entropy, -0.5)
    assert close(policy + value + entropy, 1.5625)


def test_a3c_gradients_go_where_they_should():
    rewards, values, log_probs, entropies = _rollout()
    sum(_a3c(log_probs, entropies, values, rewards, T([2.0, 0.0]), gamma=0.5, entropy_coef=0.1)).backward()
    # d/dV of 0.25 (R - V)^2 / 2 = -0.25 (R - V); the policy term sends nothing into the critic (GAE detached)
    assert close(values.grad, [[-0.375, 0.125], [-0.25, 0.25]])
    # d/dlogp = -adv / T
    assert close(log_probs.grad, [[-0.75, 0.25], [-0.5, 0.5]])


def test_a3c_bootstrap_is_not_trained():
    rewards, values, log_probs, entropies = _rollout()
    boot = T([2.0, 0.0], requires_grad=True)
    sum(_a3c(log_probs, entropies, values, rewards, boot, gamma=0.5, entropy_coef=0.01)).backward()
    assert boot.grad is None


# SYNC with m = 2 components and n = 3 actions, worked by hand
ALPHA = [0.25, 0.75]
PI1 = [[0.5, 0.25, 0.25], [0.1, 0.2, 0.7]]  # agent 1: component 0, component 1
PI2 = [[0.2, 0.3, 0.5], [0.6, 0.2, 0.2]]  # agent 2


def _out(log_alpha, log_pi):
    return PolicyOutput("sync", torch.zeros(log_pi.shape[:2]), (), log_alpha=log_alpha, log_pi=log_pi)


def _sync():
    log_alpha = T([ALPHA]).log()  # [1, 2]
    log_pi = T([[PI1, PI2]]).log()  # [1, A=2, m=2, n=3]
    return _out(log_alpha, log_pi)


def test_sync_log_prob_is_log_alpha_plus_log_pi():
    out = _sync()
    lp = log_prob(out, T([[2, 0]]), component=T([1]))
    assert close(lp, [[math.log(0.75) + math.log(0.7), math.log(0.75) + math.log(0.6)]])
    lp0 = log_prob(out, T([[1, 2]]), component=T([0]))
    assert close(lp0, [[math.log(0.25) + math.log(0.25), math.log(0.25) + math.log(0.5)]])


def test_sync_joint_by_hand_and_sums_to_one():
    joint = joint_log_probs(_sync()).exp()[0]
    # P(2, 0) = .25 * .25 * .2 + .75 * .7 * .6 = .0125 + .315
    assert close(joint[2, 0], 0.3275)
    assert close(joint.sum(), 1.0)
    # with m = 1 the joint is the outer product of the marginals
    j1 = joint_log_probs(_out(T([[0.0]]), T([[[PI1[0]], [PI2[0]]]]).log())).exp()[0]
    assert close(j1, torch.outer(T(PI1[0]), T(PI2[0])))


def test_sync_marginal_entropy_by_hand():
    h = entropy(_sync())[0]
    # agent 1's marginal: .25*[.5, .25, .25] + .75*[.1, .2, .7] = [.2, .2125, .5875]
    m1 = [0.2, 0.2125, 0.5875]
    m2 = [0.25 * 0.2 + 0.75 * 0.6, 0.25 * 0.3 + 0.75 * 0.2, 0.25 * 0.5 + 0.75 * 0.2]  # [.5, .225, .275]
    assert close(h[0], -sum(p * math.log(p) for p in m1))
    assert close(h[1], -sum(p * math.log(p) for p in m2))


def test_imitation_log_probs_by_hand():
    joint = joint_log_probs(_sync()).repeat(2, 1, 1)  # two steps with the same policy
    experts = T([[2, 0], [0, 0]])
    # P(2, 0) = .25 * .25 * .2 + .75 * .7 * .6 = .0125 + .315 = .3275; P(0, 0) = .25 * .5 * .2 + .75 * .1 * .6 = .07
    assert close(expert_log_probs(joint, experts), [math.log(0.3275), math.log(0.07)])


def test_imitation_gradient_raises_the_expert_pair():
    logits = torch.zeros(1, 3, 3, requires_grad=True)
    joint = torch.log_softmax(logits.view(1, -1), -1).view(1, 3, 3)
    (-expert_log_probs(joint, T([[1, 2]])).mean()).backward()
    g = logits.grad[0]
    assert g[1, 2] < 0 and (g.sum().abs() < 1e-6)  # gradient descent raises the expert pair's logit


@pytest.mark.parametrize("m", [1, 2, 4])
def test_sync_joint_marginals_match_marginal_entropy(m):
    g = torch.Generator().manual_seed(m)
    log_alpha = torch.log_softmax(torch.randn(3, m, generator=g), -1)
    log_pi = torch.log_softmax(torch.randn(3, 2, m, 5, generator=g), -1)
    joint = joint_log_probs(_out(log_alpha, log_pi)).exp()
    marg1 = joint.sum(2)
    h = entropy(_out(log_alpha, log_pi))
    assert close(h[:, 0], -(marg1 * marg1.log()).sum(-1), tol=1e-5)
