"""--goal-embedding: the target class as a policy input (text through CLIP's frozen text tower, or learned)."""

from __future__ import annotations

import json
from pathlib import Path

import open_clip
import pytest
import torch

from colman.classes import CLASS_INDEX, CLASSES, SEEN_TARGETS, UNSEEN_TARGETS, target_prompt
from colman.config import ModelConfig
from colman.encoders.clip_load import load_clip
from colman.errors import CheckpointError, ConfigError
from colman.policies import build_model, load_model_checkpoint, save_model_checkpoint
from colman.policies.distributions import log_marginals
from colman.policies.goal import GOAL_DIM
from weight_moments import assert_same_weights

TINY = "colman-tiny-test"
pytestmark = [pytest.mark.usefixtures("tiny_clip"), pytest.mark.numerics]  # registers TINY (tests/conftest.py)

#: The default sync, central and marginal CNN models (torch.manual_seed(0)) as colman built them before goal inputs
#: existed (commit aab6f12): the paper's models are unchanged, so the checkpoint architecture stays 2 and old
#: checkpoints load. Recorded as weight moments (tests/weight_moments.py), which hold on every CPU, where a sha1 of
#: the weights' bytes held only on the CPU that wrote it.
DEFAULT_MODELS = json.loads((Path(__file__).resolve().parents[1] / "data" / "default_models_moments.json").read_text())


def _frames(model, b: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(1)
    return torch.randint(0, 256, (b, 2, model.input_size, model.input_size, 3), dtype=torch.uint8, generator=g)


def _fake_finetuned(path, bump: float = 0.0) -> str:
    """A colman fine-tuned CLIP checkpoint of the tiny model (as colman finetune-clip writes one)."""
    model = load_clip(TINY).model
    with torch.no_grad():
        for p in model.parameters():
            p.add_(bump)
    torch.save({"open_clip_model": TINY, "state_dict": model.state_dict()}, path)
    return str(path)


def test_the_default_models_are_the_same_as_before_goals() -> None:
    for head in ("sync", "central", "marginal"):
        torch.manual_seed(0)
        m = build_model(ModelConfig(head=head))
        assert m.goal is None and not m.goal_conditioned and "goal" not in m.build_info
        assert_same_weights(m.state_dict(), DEFAULT_MODELS["models"][head])


@pytest.mark.parametrize("head", ["sync", "central", "marginal"])
def test_a_learned_goal_changes_the_policy_and_is_required(head: str) -> None:
    torch.manual_seed(0)
    model = build_model(ModelConfig(head=head, goal_embedding="learned"))
    f = _frames(model).expand(2, -1, -1, -1, -1)
    with torch.no_grad():
        out = model(f, goal=["Television", "Safe"])
        same = model(f, goal=["Television", "Television"])
    # Two rows of one batch may take different kernel paths (vector body and tail), so equal inputs give equal
    # outputs up to float32 rounding, not bit for bit: the same target within 1e-5, another target well beyond it.
    assert (out.values[0] - out.values[1]).abs().max() > 1e-3  # same frames, another target: another policy
    torch.testing.assert_close(same.values[0], same.values[1], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(log_marginals(same)[0], log_marginals(same)[1], rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="goal-conditioned"):
        model(f)
    assert model.build_info["goal"] == {"kind": "learned", "dim": GOAL_DIM}


def test_a_learned_embedding_never_learns_unseen_classes() -> None:
    """Why it is the baseline that cannot generalise: training on the seen classes leaves unseen rows untouched."""
    model = build_model(ModelConfig(goal_embedding="learned"))
    f = _frames(model, len(SEEN_TARGETS))
    model(f, goal=list(SEEN_TARGETS)).values.sum().backward()
    grad = model.goal.embedding.weight.grad
    assert all(grad[CLASS_INDEX[c]].abs().sum() > 0 for c in SEEN_TARGETS)
    assert all(grad[CLASS_INDEX[c]].abs().sum() == 0 for c in UNSEEN_TARGETS)


def test_clip_text_goal_is_the_prompt_embedding_of_the_frozen_text_tower() -> None:
    model = build_model(ModelConfig(encoder="clip", clip_model=TINY, goal_embedding="text"))
    clip = model.encoder.clip_model
    tokens = open_clip.get_tokenizer(TINY)([target_prompt(c) for c in CLASSES])
    with torch.no_grad():
        want = torch.nn.functional.normalize(clip.encode_text(tokens).float(), dim=-1)
    assert torch.allclose(model.goal.table, want, atol=1e-6)
    assert not any(p is model.goal.table for p in model.parameters())  # frozen: only the projection trains
    assert "goal.table" not in model.state_dict() and "goal.proj.weight" in model.state_dict()
    # the classes differ in the text space, unseen ones included (they have prompts, unlike learned rows)
    u, s = CLASS_INDEX[UNSEEN_TARGETS[0]], CLASS_INDEX[SEEN_TARGETS[0]]
    assert not torch.allclose(model.goal.table[u], model.goal.table[s])


def test_the_cnn_text_goal_reads_the_text_tower_of_the_given_clip(tmp_path) -> None:
    with pytest.raises(ConfigError, match="--clip-checkpoint"):
        ModelConfig(goal_embedding="text")
    with pytest.raises(ConfigError, match="needs the CLIP encoder"):  # still refused without a text goal
        ModelConfig(clip_checkpoint=_fake_finetuned(tmp_path / "a.pt"))
    ck = _fake_finetuned(tmp_path / "clip.pt")
    torch.manual_seed(0)
    cfg = ModelConfig(goal_embedding="text", clip_checkpoint=ck)
    model = build_model(cfg)
    assert model.encoder.__class__.__name__ == "CNNEncoder"
    ref = build_model(ModelConfig(encoder="clip", clip_checkpoint=ck, goal_embedding="text"))
    assert torch.equal(model.goal.table, ref.goal.table)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.01)
    path = save_model_checkpoint(tmp_path / "m.pt", model, cfg)
    loaded, cfg2, _ = load_model_checkpoint(path)
    assert cfg2 == cfg
    f = _frames(model)
    with torch.no_grad():
        assert torch.equal(model(f, goal="Stool").values, loaded(f, goal="Stool").values)
    _fake_finetuned(tmp_path / "clip.pt", bump=0.01)  # the CLIP file was replaced since: other prompt embeddings
    with pytest.raises(CheckpointError, match="text tower"):
        load_model_checkpoint(path)


def test_the_trainer_adapter_passes_the_episode_target() -> None:
    from colman.rl.adapters import GoalObservation, frames_of, goal_of
    from colman.rl.problems.furnlift_adapter import FurnLiftPolicy

    torch.manual_seed(0)
    policy = FurnLiftPolicy(build_model(ModelConfig(goal_embedding="learned")))
    frames = _frames(policy.model)[0].numpy()
    a, _ = policy.forward(GoalObservation(frames, "Safe"), policy.initial_state())
    b, _ = policy.forward(GoalObservation(frames.copy(), "Box"), policy.initial_state())
    with torch.no_grad():
        c = policy.model(torch.from_numpy(frames)[None], policy.initial_state(), goal=["Safe"])
    assert torch.equal(a.values, c.values) and not torch.equal(a.values, b.values)
    obs = GoalObservation(frames, "Safe")
    assert frames_of(obs) is frames and goal_of(obs) == "Safe"
    assert frames_of(frames) is frames and goal_of(frames) is None  # plain frames (the toy task): no target
