"""CLIP preprocessing against open_clip's own eval transform on non-square frames, and the doc's numbers."""

from __future__ import annotations

import re
from pathlib import Path

import open_clip
import pytest
import torch
from torchvision import transforms as T

from colman.encoders.base import Encoder
from colman.encoders.clip import clip_preprocess
from colman.policies import count_parameters
from colman.policies.central import CentralPolicy
from colman.policies.heads import MarginalHead, SyncHead
from colman.policies.model import TBONEPolicy
from colman.policies.registry import parameter_table

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

DOC = Path(__file__).resolve().parents[2] / "docs" / "models.md"


def _open_clip_geometry(x: torch.Tensor, size: int, resize_mode: str) -> torch.Tensor:
    """open_clip's eval transform for ``size``, its geometric steps run on a float tensor (torchvision's own
    tensor resize: antialiased bicubic, the same resampling clip_preprocess uses), so only the sizes can differ."""
    tf = open_clip.image_transform(size, is_train=False, resize_mode=resize_mode)
    out = x
    for step in tf.transforms:
        name = type(step).__name__
        if name == "Resize":
            out = T.functional.resize(out, step.size, interpolation=step.interpolation, antialias=True)
        elif name == "ResizeKeepRatio":  # its get_params reads a PIL size: the same formula on the tensor's
            h, w = out.shape[-2:]
            rh, rw = h / size, w / size
            ratio = max(rh, rw) * step.longest + min(rh, rw) * (1.0 - step.longest)
            hw = [round(h / ratio), round(w / ratio)]
            out = T.functional.resize(out, hw, interpolation=step.interpolation, antialias=True)
        elif name in ("CenterCrop", "CenterCropOrPad"):
            out = step(out)
    return out.clamp(0.0, 1.0)


@pytest.mark.parametrize("hw", [(99, 150), (150, 99), (70, 200), (64, 97), (300, 400)])
@pytest.mark.parametrize("resize_mode", ["shortest", "longest", "squash"])
def test_clip_preprocess_geometry_matches_open_clip_on_non_square_frames(hw: tuple[int, int], resize_mode: str) -> None:
    g = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (1, 3, *hw), dtype=torch.uint8, generator=g)
    cfg = {"size": 64, "mean": (0.0, 0.0, 0.0), "std": (1.0, 1.0, 1.0), "resize_mode": resize_mode}
    got = clip_preprocess(frames, cfg)
    want = _open_clip_geometry(frames.float() / 255.0, 64, resize_mode)
    assert got.shape == want.shape == (1, 3, 64, 64)
    assert torch.allclose(got, want, atol=1e-5), (got - want).abs().max()


class _Stub(Encoder):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.output_dim, self.input_size = dim, 224


def _doc_table() -> dict[str, list[int]]:
    rows = {}
    for line in DOC.read_text().splitlines():
        m = re.match(r"\| (cnn|clip ViT-B-32, no text \(512-d\)|clip ViT-B-32, text \(50-d\)) \|(.*)\|$", line)
        if m:
            rows[m.group(1)] = [int(re.sub(r"[^\d]", "", c.split("(")[0])) for c in m.group(2).split("|")]
    return rows


def test_printed_parameter_counts_in_docs_match_the_code() -> None:
    rows = _doc_table()
    assert len(rows) == 3
    table = parameter_table()
    assert rows["cnn"] == [table["marginal"], table["sync"], table["central"]]
    embed = open_clip.get_model_config("ViT-B-32")["embed_dim"]  # the image embedding the policy reads
    for key, dim in (("clip ViT-B-32, no text (512-d)", embed), ("clip ViT-B-32, text (50-d)", 50)):
        with torch.device("meta"):  # a frozen CLIP adds no trainable parameters: a stub of its width suffices
            counts = [
                count_parameters(TBONEPolicy(_Stub(dim), MarginalHead(5), "marginal")),
                count_parameters(TBONEPolicy(_Stub(dim), SyncHead(2, 5, 2), "sync")),
                count_parameters(CentralPolicy(_Stub(dim))),
            ]
        assert rows[key] == counts, key
