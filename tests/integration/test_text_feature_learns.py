"""The policy's own input path learns from the default text feature in the updates a study run makes, and not from
the softmax: a tiny CLIP fine-tuned by ``colman finetune-clip`` on a synthetic dataset, then the probe of
colman.policies.input_scale (agent embedding, LSTMCell, linear read-out, the trainer's Adam) learning "is the TV in
view" from each feature in 175 steps, about the optimiser steps of the encoders study's CLIP + text run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from colman.classes import CLASS_INDEX
from colman.cli.app import main
from colman.data.reader import ImageStore, open_index
from colman.data.synthetic import write_synthetic_dataset
from colman.encoders.clip import build_clip_encoder
from colman.policies.input_scale import probe

pytestmark = pytest.mark.numerics

TINY = {"embed_dim": 32, "vision_cfg": {"image_size": 32, "layers": 2, "width": 32, "patch_size": 8, "head_width": 16},
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 2}}  # fmt: skip


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    root = tmp_path_factory.mktemp("text_feature")
    cfg = root / "colman-text-feature-tiny.json"
    cfg.write_text(json.dumps(TINY))
    data = write_synthetic_dataset(root / "data", scenes=5, frames_per_scene=96)
    args = ["finetune-clip", "--data", str(data), "--model", str(cfg), "--runs-dir", str(root / "runs"), "--name",
            "ft", "--no-emissions", "--batch-size", "16", "--lr", "3e-3", "--epochs", "8", "--freeze", "1"]  # fmt: skip
    assert main(args) == 0
    index = open_index(str(data))
    rows = np.arange(len(index))
    frames = torch.from_numpy(ImageStore(index).get(rows)).permute(0, 3, 1, 2).contiguous()
    tv = torch.from_numpy(index.targets[rows, CLASS_INDEX["Television"]] > 0)
    assert 0.1 < float(tv.float().mean()) < 0.9
    return str(root / "runs" / "ft" / "clip_best.pt"), frames, tv


def _gain(tuned, kind: str) -> float:
    ck, frames, tv = tuned
    feats = build_clip_encoder(checkpoint=ck, text=True, text_feature=kind, cache_size=0)(frames)
    return float(np.mean([probe(feats, tv, steps=175, seed=s)["gain"] for s in range(2)]))


def test_the_default_text_feature_teaches_the_policys_input_path_and_the_softmax_does_not(tuned) -> None:
    default = _gain(tuned, "similarity")
    softmax = _gain(tuned, "softmax")
    assert default >= 0.1  # a tenth of the constant guess's log-loss learnt away in 175 updates
    assert softmax < 0.1 and softmax < default / 3
    assert _gain(tuned, "standardised") >= 0.1  # the fine-tuned checkpoint's statistics undo the softmax's scale


def test_the_probe_scores_against_the_constant_guess() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(200, 4, generator=g)
    y = x[:, 0] > 0  # learnable from the first column
    learnt = probe(x, y, steps=200, seed=1)
    assert learnt["gain"] > 0.3 and learnt["loss"] < learnt["constant"]
    noise = probe(torch.zeros(200, 4), y, steps=200, seed=1)  # a constant input: nothing to learn
    assert noise["gain"] < 0.05
    assert probe(x, y, steps=20, seed=2) == probe(x, y, steps=20, seed=2)  # the seed fixes split and weights
    with pytest.raises(ValueError, match=r"\[N, D\]"):
        probe(x[:, 0], y)
