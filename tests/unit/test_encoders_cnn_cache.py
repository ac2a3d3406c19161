"""CNN encoder (sizes, ImageNet normalisation, resizing) and the frozen-encoder embedding cache."""

from __future__ import annotations

import pytest
import torch

from colman.encoders.cache import EmbeddingCache, frame_digest
from colman.encoders.cnn import IMAGENET_MEAN, IMAGENET_STD, CNNEncoder

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def test_cnn_layer_sides_and_output_width() -> None:
    enc = CNNEncoder(64)
    sides = []
    for conv in (enc.conv1, enc.conv2, enc.conv3, enc.conv4):
        conv.register_forward_hook(lambda m, i, o: sides.append(o.shape[-1]))
    out = enc(torch.zeros(2, 3, 84, 84, dtype=torch.uint8))
    assert sides == [84, 40, 19, 9]  # before each 2x2 pool: 42, 20, 9, 4 after
    assert out.shape == (2, 1024) and enc.output_dim == 1024
    assert CNNEncoder(19)(torch.zeros(1, 3, 84, 84, dtype=torch.uint8)).shape == (1, 19 * 16)


def test_cnn_imagenet_normalisation_by_hand() -> None:
    frame = torch.full((1, 3, 84, 84), 51, dtype=torch.uint8)  # 51/255 = 0.2
    x = CNNEncoder().preprocess(frame)
    for c in range(3):
        expected = (0.2 - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
        assert torch.allclose(x[0, c], torch.full((84, 84), expected), atol=1e-6)


def test_cnn_scales_other_sizes_to_84() -> None:
    enc = CNNEncoder()
    frame = torch.full((1, 3, 168, 168), 200, dtype=torch.uint8)
    assert enc.preprocess(frame).shape == (1, 3, 84, 84)
    small = torch.full((1, 3, 84, 84), 200, dtype=torch.uint8)
    assert torch.allclose(enc(frame), enc(small), atol=1e-5)  # a constant image is the same at any size


def _counting_encoder(calls: list[int]):
    def encode(frames: torch.Tensor) -> torch.Tensor:
        calls.append(frames.shape[0])
        return frames.float().flatten(1).mean(1, keepdim=True).repeat(1, 4)

    return encode


def _frames(values: list[int]) -> torch.Tensor:
    return torch.stack([torch.full((3, 8, 8), v, dtype=torch.uint8) for v in values])


def test_cache_hits_misses_and_duplicates_in_one_batch() -> None:
    calls: list[int] = []
    cache = EmbeddingCache(16)
    enc = _counting_encoder(calls)
    first = cache.lookup(_frames([1, 2, 1]), enc)  # both agents see frame 1: encoded once
    assert calls == [2] and cache.misses == 2 and cache.hits == 1
    second = cache.lookup(_frames([2, 1, 3]), enc)
    assert calls == [2, 1] and cache.hits == 3 and cache.misses == 3
    assert cache.hit_rate == 0.5 and len(cache) == 3
    assert torch.equal(first[0], second[1]) and torch.equal(first[1], second[0])
    assert torch.equal(second, enc(_frames([2, 1, 3])))  # cached values are exactly the encoder's
    stats = cache.stats()
    assert stats["entries"] == 3 and stats["bytes"] == 3 * 4 * 4


def test_cache_is_lru_bounded() -> None:
    calls: list[int] = []
    cache = EmbeddingCache(2)
    enc = _counting_encoder(calls)
    cache.lookup(_frames([1]), enc)
    cache.lookup(_frames([2]), enc)
    cache.lookup(_frames([1]), enc)  # 1 is now most recent
    cache.lookup(_frames([3]), enc)  # evicts 2
    assert len(cache) == 2
    cache.lookup(_frames([1]), enc)
    assert calls == [1, 1, 1]  # 1 still cached
    cache.lookup(_frames([2]), enc)
    assert calls == [1, 1, 1, 1]  # 2 had been evicted


def test_cache_disabled_encodes_everything() -> None:
    calls: list[int] = []
    cache = EmbeddingCache(0)
    cache.lookup(_frames([1, 1]), _counting_encoder(calls))
    assert calls == [2] and cache.hits == 0 and cache.misses == 2 and len(cache) == 0


def test_digest_depends_on_bytes_and_shape() -> None:
    a = torch.zeros(3, 4, 4, dtype=torch.uint8)
    assert frame_digest(a) == frame_digest(a.clone())
    b = a.clone()
    b[0, 0, 0] = 1
    assert frame_digest(a) != frame_digest(b)
    assert frame_digest(a) != frame_digest(a.reshape(3, 2, 8))


def test_entries_cached_under_inference_mode_work_in_training() -> None:
    cache = EmbeddingCache(4)
    enc = _counting_encoder([])
    with torch.inference_mode():  # e.g. an evaluation pass in the same process
        cache.lookup(_frames([5]), enc)
    layer = torch.nn.Linear(4, 1)
    layer(cache.lookup(_frames([5]), enc)).sum().backward()  # a cache hit feeding a graph
    assert layer.weight.grad is not None and cache.hits == 1


def _out_of_place(enc: CNNEncoder, frames: torch.Tensor) -> torch.Tensor:
    """The encoder as the formula reads: (x / 255 - mean) / std, then relu(pool(conv(x))) per layer, no in-place op."""
    x = frames.float() / 255.0
    x = (x - enc.mean) / enc.std
    for conv in (enc.conv1, enc.conv2, enc.conv3, enc.conv4):
        x = torch.relu(enc.pool(conv(x)))
    return x.flatten(1)


def test_cnn_in_place_steps_give_the_formula_bit_for_bit_in_both_layouts() -> None:
    torch.manual_seed(0)
    frames = torch.randint(0, 256, (6, 3, 84, 84), dtype=torch.uint8)
    kept = frames.clone()
    for channels_last in (False, True):
        enc = CNNEncoder()
        if channels_last:
            enc = enc.to(memory_format=torch.channels_last)
        seen: list[torch.Tensor] = []
        enc.conv1.register_forward_hook(lambda m, i, o, seen=seen: seen.append(i[0]))
        out = enc(frames)
        grads = torch.autograd.grad(out.square().sum(), list(enc.parameters()))
        ref = _out_of_place(enc, frames)
        ref_grads = torch.autograd.grad(ref.square().sum(), list(enc.parameters()))
        assert torch.equal(out, ref)
        assert all(torch.equal(g, r) for g, r in zip(grads, ref_grads, strict=True))
        # channels-last weights get channels-last frames: the convolution has no layout to convert
        assert seen[0].is_contiguous(memory_format=torch.channels_last) is channels_last
    assert torch.equal(frames, kept)  # the caller's frames are not written
