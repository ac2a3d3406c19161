"""The frozen-trunk split: head(trunk(x)) is exactly the model's own encoder, and freezing sets the right params."""

from __future__ import annotations

import json

import pytest
import torch

from colman.classes import prompts
from colman.errors import ConfigError
from colman.finetune.models import resolve_model
from colman.finetune.towers import TowerSplit

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

TINY = {"embed_dim": 32, "vision_cfg": {"image_size": 32, "layers": 3, "width": 32, "patch_size": 8, "head_width": 16},
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 2}}  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    import open_clip

    p = tmp_path_factory.mktemp("cfg") / "colman-test-towers.json"
    p.write_text(json.dumps(TINY))
    name = resolve_model(str(p))
    torch.manual_seed(0)
    model = open_clip.create_model(name, pretrained=None).eval()
    return model, open_clip.get_tokenizer(name)(prompts())


@pytest.mark.parametrize("freeze", ["all-but-last", "0", "2", "3", "9"])
def test_head_of_trunk_is_the_encoder(tiny, freeze):
    model, tokens = tiny
    split = TowerSplit(model, freeze)
    x = torch.randn(4, 3, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(split.image_head(split.image_trunk(x)), model.encode_image(x), rtol=0, atol=1e-6)
        torch.testing.assert_close(
            split.text_head(split.text_trunk(tokens), tokens), model.encode_text(tokens), rtol=0, atol=1e-5
        )


def test_shortened_prompts_give_the_same_text_features(tiny):
    model, tokens = tiny
    split = TowerSplit(model, "none")
    assert split.text.shorten(tokens).shape[1] < 20  # "a photo of a ..." is far shorter than 77 tokens
    with torch.no_grad():
        torch.testing.assert_close(split.text_full(tokens), model.encode_text(tokens), rtol=0, atol=1e-5)


def test_freeze_sets(tiny):
    model, _ = tiny
    names = {id(p): n for n, p in model.named_parameters()}
    proj = {names[id(p)] for p in TowerSplit(model, "all-but-last").apply_freeze()}
    assert proj == {"visual.proj", "text_projection", "logit_scale"}
    two = {names[id(p)] for p in TowerSplit(model, "2").apply_freeze()}
    assert "visual.transformer.resblocks.2.attn.in_proj_weight" in two
    assert not any(
        n.startswith(("visual.transformer.resblocks.0.", "visual.transformer.resblocks.1.", "visual.conv1"))
        for n in two
    )
    assert not any(
        n.startswith(("transformer.resblocks.0.", "transformer.resblocks.1.", "token_embedding")) for n in two
    )
    assert "ln_final.weight" in two and "visual.ln_post.weight" in two
    assert sum(p.requires_grad for p in model.parameters()) == len(two)
    assert len(TowerSplit(model, "none").apply_freeze()) == len(list(model.parameters()))


def test_freeze_needs_a_vit(tmp_path):
    import open_clip

    p = tmp_path / "colman-test-resnet.json"
    p.write_text(json.dumps({**TINY, "vision_cfg": {"image_size": 32, "layers": [1, 1, 1, 1], "width": 8}}))
    model = open_clip.create_model(resolve_model(str(p)), pretrained=None)
    with pytest.raises(ConfigError, match="--freeze none"):
        TowerSplit(model, "all-but-last")
    assert TowerSplit(model, "none").apply_freeze()  # full fine-tuning works with any tower
