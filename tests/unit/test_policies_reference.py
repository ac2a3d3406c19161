"""The models as Cordial Sync's FurnLift code builds them: belief ReLU, initialisation, central state, marginal width.

Every expected value below is derived from the reference code's logic (Cordial Sync's ``rl_multi_agent/models.py``
and ``utils/net_util.py``; the COLMAN code's ``Model`` is the same), not from colman's output:

- the belief MLPs (``after_talk_mlp``, ``after_reply_mlp``, the central ``after_lstm_mlp``) end in ``nn.ReLU``, so
  belief - input >= 0 everywhere;
- the constructors call ``norm_col_init(actor, 0.01)``, then ``self.apply(weights_init)``, then
  ``norm_col_init(talk/reply classifier, 0.01)``: actors and critics end up uniform(+-sqrt(6 / (fan_in + fan_out))),
  the classifiers with rows of L2 norm 0.01, every bias of a Linear 0; ``weights_init`` matches only class names
  with "Conv" / "Linear", so the LSTM keeps PyTorch's uniform(+-1/sqrt(512)) weights and biases;
- the central model's marginal actors are ``norm_col_init(0.01)`` after ``weights_init``; its joint actor and critic
  keep ``weights_init``; its hidden state is ``(final_state, c)`` with final_state = x + after_lstm_mlp(x);
- ``binary_search_for_model_with_least_upper_bound_parameters(lower=64, upper=128)`` returns the least width whose
  marginal model reaches the mixture model's parameter count.
"""

from __future__ import annotations

import math

import pytest
import torch

from colman.config import ModelConfig
from colman.policies import build_model, count_parameters
from colman.policies.registry import least_upper_bound, matched_marginal_channels

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

LSTM_BOUND = 1 / math.sqrt(512)  # PyTorch's LSTM default init: uniform(+-1/sqrt(hidden))


def _xavier_bound(layer: torch.nn.Linear) -> float:
    return math.sqrt(6.0 / (layer.in_features + layer.out_features))


def _assert_uniform(w: torch.Tensor, bound: float) -> None:
    """Values of uniform(+-bound): inside the bound, filling it, with std bound / sqrt(3)."""
    w = w.detach().flatten()
    assert w.abs().max() <= bound + 1e-7
    assert w.abs().max() > 0.9 * bound
    assert w.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.2)


def _assert_norm_rows(w: torch.Tensor, norm: float = 0.01) -> None:
    assert torch.allclose(w.detach().norm(dim=1), torch.full((w.shape[0],), norm), rtol=1e-5)


@pytest.fixture(scope="module")
def sync():
    torch.manual_seed(0)
    return build_model(ModelConfig(head="sync", cnn_channels=8))


@pytest.fixture(scope="module")
def central():
    torch.manual_seed(0)
    return build_model(ModelConfig(head="central", cnn_channels=8))


def test_talk_and_reply_belief_updates_are_never_negative(sync) -> None:
    torch.manual_seed(3)
    x = torch.randn(64, 2, 512) * 3  # any belief, positive or negative
    for rnd in (sync.core.talk, sync.core.reply):
        out, _, _ = rnd(x)
        update = out - x
        assert (update >= 0).all()  # the reference MLP ends in ReLU
        assert (update > 0).any() and (update == 0).any()  # a ReLU, not a constant


def test_whole_model_belief_is_at_least_the_lstm_output(sync) -> None:
    frames = torch.randint(0, 256, (3, 2, 84, 84, 3), dtype=torch.uint8)
    with torch.no_grad():
        feats = sync.encode(frames)
        state = sync.initial_state(3)
        b, a, _ = feats.shape
        emb = sync.core.agent_embedding.unsqueeze(0).expand(b, a, -1)
        h, _ = sync.core.lstm(
            torch.cat([feats, emb], -1).reshape(b * a, -1), tuple(s.reshape(b * a, -1) for s in state)
        )
        out = sync(frames, state)
    assert (out.extras["belief"].reshape(b * a, -1) - h >= -1e-6).all()  # two non-negative residual updates


def test_central_belief_mlp_ends_in_relu_and_is_the_recurrent_state(central) -> None:
    torch.manual_seed(4)
    x = torch.randn(32, 512) * 3
    assert (central.mlp(x) >= 0).all() and (central.mlp(x) > 0).any()
    frames = torch.randint(0, 256, (2, 2, 84, 84, 3), dtype=torch.uint8)
    with torch.no_grad():
        out = central(frames)
        h, c = central.lstm(torch.relu(central.fuse(central.encode(frames).reshape(2, -1))), central.initial_state(2))
    belief = out.extras["belief"]
    assert torch.allclose(belief, h + central.mlp(h), atol=1e-6)
    assert torch.equal(out.state[0], belief) and torch.allclose(out.state[1], c, atol=1e-6)  # (final_state, c)
    assert not torch.allclose(out.state[0], h)


def test_tbone_initialisation_matches_the_reference_procedure(sync) -> None:
    for rnd in (sync.core.talk, sync.core.reply):  # symbol classifiers: norm_col_init(0.01) after weights_init
        _assert_norm_rows(rnd.speak.weight)
        assert (rnd.speak.bias == 0).all()
        for lin in (m for m in rnd.mlp if isinstance(m, torch.nn.Linear)):
            _assert_uniform(lin.weight, _xavier_bound(lin))
            assert (lin.bias == 0).all()
    for layer in (sync.head.actor, sync.head.critic):  # weights_init overwrote the actor's norm_col_init
        _assert_uniform(layer.weight, _xavier_bound(layer))
        assert (layer.bias == 0).all()
    assert not torch.allclose(sync.head.actor.weight.norm(dim=1), torch.full((10,), 0.01), rtol=0.5)
    for name, p in sync.core.lstm.named_parameters():  # PyTorch's default, biases included (not zeroed)
        _assert_uniform(p, LSTM_BOUND)
        assert (p != 0).all(), name
    conv = sync.encoder.conv1  # weights_init bound (fan over k x k) times the ReLU gain
    fan_in, fan_out = 3 * 25, 32 * 25
    _assert_uniform(conv.weight, math.sqrt(6.0 / (fan_in + fan_out)) * math.sqrt(2.0))
    assert (conv.bias == 0).all()


def test_marginal_head_actor_and_critic_are_fan_uniform() -> None:
    torch.manual_seed(1)
    model = build_model(ModelConfig(head="marginal", cnn_channels=8))
    for layer in (model.head.actor, model.head.critic):
        _assert_uniform(layer.weight, _xavier_bound(layer))
        assert (layer.bias == 0).all()
    _assert_norm_rows(model.core.talk.speak.weight)


def test_central_initialisation_matches_the_reference_procedure(central) -> None:
    _assert_norm_rows(central.marginal_actor.weight)  # each agent's marginal actor: norm_col_init(0.01)
    assert (central.marginal_actor.bias == 0).all()
    for layer in (central.joint_actor, central.critic, central.fuse):
        _assert_uniform(layer.weight, _xavier_bound(layer))
        assert (layer.bias == 0).all()
    for _, p in central.lstm.named_parameters():
        _assert_uniform(p, LSTM_BOUND)


def test_least_upper_bound_search_follows_the_reference_rule() -> None:
    sizes = {c: 10 * c for c in range(64, 129)}
    assert least_upper_bound(sizes.__getitem__, 655, 64, 128) == 66  # 650 < 655 <= 660: the upper neighbour
    assert least_upper_bound(sizes.__getitem__, 650, 64, 128) == 65  # an exact hit
    assert least_upper_bound(sizes.__getitem__, 640, 64, 128) == 64
    assert least_upper_bound(sizes.__getitem__, 10**6, 64, 128) == 128


def test_marginal_width_is_65_for_the_default_config() -> None:
    # Hand count from the reference layers at 64 channels: SYNC adds an actor Linear(512 -> 10) instead of
    # Linear(512 -> 5) (+2,565) and the mixture MLP 16 -> 64 -> 64 -> 2 (1,088 + 4,160 + 130 = 5,378): 7,943 more.
    # One more final channel adds conv4 64*9 + 1 = 577 and 16 LSTM inputs x 4 gates x 512 = 32,768: 33,345.
    # So 64 channels fall short and 65 is the least upper bound in [64, 128] (the old "closest" rule gave 64).
    target = count_parameters(build_model(ModelConfig(head="sync", cnn_channels=64)))
    at64 = count_parameters(build_model(ModelConfig(head="marginal", cnn_channels=64)))
    at65 = count_parameters(build_model(ModelConfig(head="marginal", cnn_channels=65)))
    assert target - at64 == 7943 and at65 - at64 == 33345
    assert matched_marginal_channels(ModelConfig()) == 65
    model = build_model(ModelConfig(head="marginal"))
    assert model.build_info["cnn_channels"] == 65 and model.encoder.output_dim == 65 * 16


def test_central_joint_logits_add_the_outer_product_of_the_marginal_logits() -> None:
    # Cordial Sync: combined = joint_actor(s).view(5, 5) + m1(s).unsqueeze(2) * m2(s).unsqueeze(1), then softmax over 25
    torch.manual_seed(2)
    central = build_model(ModelConfig(head="central", cnn_channels=8))
    frames = torch.randint(0, 256, (1, 2, 84, 84, 3), dtype=torch.uint8)
    with torch.no_grad():
        for layer in (central.marginal_actor, central.joint_actor):  # away from the near-zero init, to see the term
            layer.weight.normal_(0, 0.2)
        out = central(frames)
        s = out.extras["belief"][0]
        m = central.marginal_actor(s).view(2, 5)
        expected = central.joint_actor(s).view(5, 5) + torch.outer(m[0], m[1])
    assert torch.allclose(out.log_joint[0], torch.log_softmax(expected.flatten(), 0).view(5, 5), atol=1e-5)
