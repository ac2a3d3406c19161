"""Fine-tuning and RL compute the same class softmax from the same CLIP checkpoint (logit scale and bias).

open_clip's CLIP logits are ``logit_scale.exp() * cos + logit_bias`` (``CLIP.forward``), with no clamp at use: its
training loop bounds the *parameter* instead. A checkpoint whose scale went past 100 (or that has a bias) must give
RL's text feature exactly the softmax fine-tuning optimised; RL used to clamp at 100 and drop the bias.
"""

from __future__ import annotations

import json
import math

import open_clip
import pytest
import torch

from colman.classes import prompts
from colman.encoders.clip import build_clip_encoder, class_logits, clip_preprocess
from colman.encoders.clip_load import preprocess_record
from colman.finetune.clip import PROMPT_TEMPLATE
from colman.finetune.towers import logits as finetune_logits

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

BIASED = "colman-tiny-bias-test"
CONFIG = {
    "embed_dim": 64,
    "init_logit_bias": -3.0,  # open_clip's SigLIP-style learnt bias
    "vision_cfg": {"image_size": 64, "layers": 1, "width": 64, "patch_size": 16, "head_width": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 64, "heads": 2, "layers": 1},
}


def test_class_logits_by_hand() -> None:
    image = torch.tensor([[3.0, 0.0], [1.0, 1.0]])
    text = torch.tensor([[2.0, 0.0], [0.0, 5.0]])
    got = class_logits(image, text, torch.tensor(math.log(200.0)), torch.tensor(-1.0))
    c = 1 / math.sqrt(2)
    expected = torch.tensor([[200.0 - 1, -1.0], [200 * c - 1, 200 * c - 1]])  # no clamp at 100
    assert torch.allclose(got, expected, atol=1e-4)
    assert torch.allclose(class_logits(image, text, torch.tensor(0.0)), torch.tensor([[1.0, 0.0], [c, c]]))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("biased_cfg")
    (d / f"{BIASED}.json").write_text(json.dumps(CONFIG))
    open_clip.add_model_config(d)
    torch.manual_seed(0)
    model = open_clip.create_model(BIASED, pretrained=None)
    with torch.no_grad():
        model.logit_scale.fill_(math.log(250.0))  # past the 100 RL used to clamp at
        model.logit_bias.fill_(-2.5)
    path = d / "ft.pt"
    torch.save({"open_clip_model": BIASED, "state_dict": model.state_dict(), "open_clip_config": CONFIG,
                "prompt_template": PROMPT_TEMPLATE, "preprocess": preprocess_record(model)}, path)  # fmt: skip
    return model.eval(), path


def test_one_checkpoint_one_frame_equal_outputs(checkpoint) -> None:
    model, path = checkpoint
    g = torch.Generator().manual_seed(5)
    frame = torch.randint(0, 256, (1, 64, 64, 3), dtype=torch.uint8, generator=g)
    tokens = open_clip.get_tokenizer(BIASED)(prompts(PROMPT_TEMPLATE))
    with torch.no_grad():  # what colman finetune-clip computes (evaluate / the training loss)
        image = model.encode_image(clip_preprocess(frame.permute(0, 3, 1, 2), preprocess_record(model)))
        tuned = torch.softmax(finetune_logits(model, image, model.encode_text(tokens)), dim=-1)
    # what RL's policy reads with --text-feature softmax
    enc = build_clip_encoder(BIASED, checkpoint=str(path), text=True, cache_size=0, text_feature="softmax")
    rl = enc(frame.permute(0, 3, 1, 2).contiguous())
    assert rl.shape == tuned.shape == (1, 50)
    assert torch.allclose(rl, tuned, atol=1e-5)
    capped = torch.softmax(  # the old RL rule (scale clamped at 100) is measurably another distribution
        100.0
        * torch.nn.functional.normalize(image, dim=-1)
        @ torch.nn.functional.normalize(enc.text_features, dim=-1).T,
        dim=-1,
    )
    assert (capped - tuned).abs().max() > 1e-3
