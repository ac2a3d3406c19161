"""TBONE core: sizes, the hidden state replaced by the post-reply belief, and what communication does."""

from __future__ import annotations

import pytest
import torch

from colman.config import ModelConfig
from colman.policies import build_model
from colman.policies.tbone import TBONECore, heard_index

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def test_sizes_follow_cordial_syncs_models() -> None:
    core = TBONECore(1024, n_agents=2)
    assert core.agent_embedding.shape == (2, 8)
    assert (core.lstm.input_size, core.lstm.hidden_size) == (1032, 512)
    for rnd in (core.talk, core.reply):
        assert (rnd.speak.in_features, rnd.speak.out_features) == (512, 2)
        assert rnd.symbols.weight.shape == (2, 8)
        assert [(m.in_features, m.out_features) for m in rnd.mlp if isinstance(m, torch.nn.Linear)] == [
            (520, 520),
            (520, 512),
        ]


def test_heard_index() -> None:
    assert heard_index(2, True).tolist() == [[1], [0]]
    assert heard_index(2, False).tolist() == [[0], [1]]
    assert heard_index(3, True).tolist() == [[1, 2], [0, 2], [0, 1]]


def test_state_is_the_post_reply_belief_and_messages_are_soft() -> None:
    torch.manual_seed(0)
    core = TBONECore(16)
    out = core(torch.randn(3, 2, 16), core.initial_state(3))
    assert out.belief.shape == (3, 2, 512)
    assert out.state[0] is out.belief and out.state[1].shape == (3, 2, 512)
    for p in (out.talk_probs, out.reply_probs):
        assert torch.allclose(p.sum(-1), torch.ones(3, 2))
    expected = out.reply_probs @ core.reply.symbols.weight  # probability-weighted symbol embedding
    assert torch.allclose(out.reply_messages, expected)


def _two_runs(comm: bool) -> tuple[torch.Tensor, torch.Tensor]:
    torch.manual_seed(1)
    core = TBONECore(16, comm=comm)
    feats = torch.randn(1, 2, 16)
    changed = feats.clone()
    changed[0, 0] += 3.0  # only agent 0 sees something different
    a = core(feats, core.initial_state(1)).belief
    b = core(changed, core.initial_state(1)).belief
    return a, b


def test_communication_changes_the_other_agents_belief() -> None:
    a, b = _two_runs(comm=True)
    assert not torch.allclose(a[0, 1], b[0, 1])


def test_without_communication_the_other_agents_belief_is_untouched() -> None:
    a, b = _two_runs(comm=False)
    assert not torch.allclose(a[0, 0], b[0, 0])  # agent 0's own belief does change
    assert torch.equal(a[0, 1], b[0, 1])


def test_no_comm_sync_policy_of_agent_1_ignores_agent_0s_frame() -> None:
    torch.manual_seed(2)
    model = build_model(ModelConfig(head="sync", comm=False))
    frames = torch.randint(0, 256, (1, 2, 84, 84, 3), dtype=torch.uint8)
    other = frames.clone()
    other[0, 0] = 255 - other[0, 0]
    with torch.no_grad():
        a, b = model(frames), model(other)
    assert torch.equal(a.log_pi[0, 1], b.log_pi[0, 1]) and torch.equal(a.log_alpha, b.log_alpha)
    assert not torch.equal(a.log_pi[0, 0], b.log_pi[0, 0])
    model_comm = build_model(ModelConfig(head="sync", comm=True))
    with torch.no_grad():
        a, b = model_comm(frames), model_comm(other)
    assert not torch.equal(a.log_pi[0, 1], b.log_pi[0, 1])
