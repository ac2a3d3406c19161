"""The frame-digest cache never hands one frame's or one model's embedding to another."""

from __future__ import annotations

import pytest
import torch

from colman.encoders.clip import build_clip_encoder, clip_preprocess

TINY = "colman-tiny-test"

pytestmark = [pytest.mark.usefixtures("tiny_clip"), pytest.mark.numerics]  # registers TINY (tests/conftest.py)


def _direct(enc, frames: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        img = enc.clip_model.encode_image(clip_preprocess(frames, enc.preprocess_cfg)).float()
    if not enc.text:
        return img
    return img @ enc.text_features.T  # the default text feature: raw image-text dot products


def test_cache_is_keyed_by_frame_and_owned_by_one_model() -> None:
    g = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (3, 3, 64, 64), dtype=torch.uint8, generator=g)
    plain, text = build_clip_encoder(TINY), build_clip_encoder(TINY, text=True)
    other = build_clip_encoder(TINY)
    with torch.no_grad():  # a second image tower with other weights
        for p in other.clip_model.parameters():
            p.add_(0.05)
    for enc in (plain, text, other):
        first = enc(frames)
        assert torch.allclose(first, _direct(enc, frames), atol=1e-5)
        assert torch.equal(enc(frames), first) and enc.cache.hits == 3  # served from the cache, same numbers
    assert not torch.allclose(plain(frames), other(frames), atol=1e-3)  # no sharing between models
    edited = frames.clone()
    edited[1, 0, 5, 5] ^= 1  # one bit of one pixel: a different frame
    assert torch.allclose(plain(edited), _direct(plain, edited), atol=1e-5)
    assert plain.cache.misses == 4
    tall = frames[:1].reshape(1, 3, 128, 32)  # same bytes, other shape: not the cached 64x64 frame
    assert torch.allclose(plain(tall), _direct(plain, tall), atol=1e-5)
    assert plain.cache.misses == 5
