"""build_model for every encoder x head: shapes, frame layouts, gradients, state helpers, parameter counts."""

from __future__ import annotations

import pytest
import torch

from colman.config import ModelConfig
from colman.errors import ConfigError
from colman.policies import (
    build_model,
    count_parameters,
    detach_state,
    entropy,
    joint_probs,
    log_prob,
    parameter_table,
    reset_state,
    sample,
)

TINY = "colman-tiny-test"


pytestmark = [pytest.mark.usefixtures("tiny_clip"), pytest.mark.numerics]  # registers TINY (tests/conftest.py)


ENCODERS = {
    "cnn": {"encoder": "cnn"},
    "clip": {"encoder": "clip", "clip_model": TINY},
    "clip-text": {"encoder": "clip", "text": True, "clip_model": TINY},
}


@pytest.mark.parametrize("head", ["marginal", "sync", "central"])
@pytest.mark.parametrize("enc", list(ENCODERS))
def test_output_shapes_for_every_encoder_and_head(enc: str, head: str) -> None:
    model = build_model(ModelConfig(head=head, **ENCODERS[enc]))
    size = model.input_size
    assert size == (84 if enc == "cnn" else 64)
    feat = {"cnn": {"marginal": 65, "sync": 64, "central": 19}[head] * 16, "clip": 64, "clip-text": 50}[enc]
    assert model.encoder.output_dim == feat
    b = 3
    frames = torch.randint(0, 256, (b, 2, size, size, 3), dtype=torch.uint8)
    state = model.initial_state(b)
    out = model(frames, state)
    out = model(frames, out.state)  # a second step from the returned state
    assert out.values.shape == (b, 2) and out.kind == head
    assert joint_probs(out).shape == (b, 5, 5)
    assert torch.allclose(joint_probs(out).sum((1, 2)), torch.ones(b), atol=1e-5)
    assert [s.shape for s in out.state] == [s.shape for s in state]
    if head == "central":
        assert out.shared_critic and torch.equal(out.values[:, 0], out.values[:, 1])
    else:
        m = 2 if head == "sync" else 1
        assert out.log_alpha.shape == (b, m) and out.log_pi.shape == (b, 2, m, 5)
        assert out.state[0].shape == (b, 2, 512)
    one = model(frames[:1], tuple(s[:1] for s in state))  # B = 1, the A3C case
    assert one.values.shape == (1, 2)


def test_both_frame_layouts_give_the_same_output() -> None:
    torch.manual_seed(0)
    model = build_model(ModelConfig(head="sync"))
    hwc = torch.randint(0, 256, (2, 2, 84, 84, 3), dtype=torch.uint8)
    with torch.no_grad():
        a = model(hwc)
        b = model(hwc.permute(0, 1, 4, 2, 3).contiguous())
        c = model(hwc.numpy())
    assert torch.equal(a.log_pi, b.log_pi) and torch.equal(a.log_pi, c.log_pi)
    with pytest.raises(ConfigError, match="uint8"):
        model(hwc.float())
    with pytest.raises(ConfigError, match="shape"):
        model(hwc[:, :1])


def test_gradients_reach_trainable_parts_only() -> None:
    for cfg in (ModelConfig(head="sync"), ModelConfig(head="sync", encoder="clip", text=True, clip_model=TINY)):
        model = build_model(cfg)
        size = model.input_size
        out = model(torch.randint(0, 256, (1, 2, size, size, 3), dtype=torch.uint8))
        s = sample(out, torch.Generator().manual_seed(0))
        loss = -(log_prob(out, s.actions, s.component).sum()) - entropy(out).sum() + out.values.pow(2).sum()
        loss.backward()
        grads = {n: p.grad for n, p in model.named_parameters()}
        assert all(g is not None for g in grads.values())  # every trainable weight is used
        if cfg.encoder == "cnn":
            assert grads["encoder.conv1.weight"].abs().sum() > 0
        else:
            assert not any(n.startswith("encoder.") for n in grads)  # frozen CLIP is not a parameter
            assert all(p.grad is None for p in model.encoder.clip_model.parameters())
        assert grads["core.lstm.weight_ih"].abs().sum() > 0 and grads["head.alpha.0.weight"].abs().sum() > 0


def test_reset_and_detach_state() -> None:
    model = build_model(ModelConfig(head="marginal"))
    out = model(torch.randint(0, 256, (3, 2, 84, 84, 3), dtype=torch.uint8))
    st = reset_state(out.state, torch.tensor([False, True, False]))
    assert torch.equal(st[0][1], torch.zeros(2, 512)) and torch.equal(st[0][0], out.state[0][0])
    assert all(not s.requires_grad for s in detach_state(out.state))


def test_parameter_counts_marginal_matches_sync_within_two_percent(capsys) -> None:
    table = parameter_table()
    rows = [f"cnn {k}: {v:,}" for k, v in table.items()]
    assert abs(table["marginal"] - table["sync"]) / table["sync"] < 0.02
    for extra, label in ((ENCODERS["clip"], "clip"), (ENCODERS["clip-text"], "clip+text")):
        counts = {h: count_parameters(build_model(ModelConfig(head=h, **extra))) for h in ("marginal", "sync")}
        rows += [f"{label} {k}: {v:,}" for k, v in counts.items()]
        assert abs(counts["marginal"] - counts["sync"]) / counts["sync"] < 0.02
    m13 = parameter_table(mixture=13)  # a bigger mixture: the search widens the marginal CNN to keep up
    assert abs(m13["marginal"] - m13["sync"]) / m13["sync"] < 0.02 and m13["marginal"] > table["marginal"]
    with capsys.disabled():
        print("\nparameter counts (tiny CLIP for clip rows): " + "; ".join(rows))
    assert count_parameters(build_model(ModelConfig(head="sync"))) == table["sync"]


def test_bad_configs_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="needs the CLIP encoder"):
        ModelConfig(encoder="cnn", text=True)
    with pytest.raises(ConfigError, match="not one of"):
        ModelConfig(head="nope")
    with pytest.raises(ConfigError, match="2 agents"):
        build_model(ModelConfig(head="sync"), n_agents=3)
    model = build_model(ModelConfig(head="marginal"), n_agents=3)  # marginal TBONE runs for any number of agents
    out = model(torch.randint(0, 256, (1, 3, 84, 84, 3), dtype=torch.uint8))
    assert out.values.shape == (1, 3)
