"""Frozen CLIP encoder on a tiny open_clip config: preprocessing, the 50-class text feature, weight sources, freezing.

ViT-B-32 is never built here (too slow for the fast suite); only its offline-download error path is exercised,
which fails before any model is built.
"""

from __future__ import annotations

import numpy as np
import open_clip
import pytest
import torch
from PIL import Image

from colman.classes import CLASSES, prompts
from colman.encoders.clip import build_clip_encoder, clip_preprocess
from colman.encoders.clip_load import load_clip
from colman.errors import CheckpointError, ConfigError, DataError

TINY = "colman-tiny-test"


pytestmark = [pytest.mark.usefixtures("tiny_clip"), pytest.mark.numerics]  # registers TINY (tests/conftest.py)


def _frames(n: int, size: int = 64, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, generator=g)


def test_tensor_preprocessing_matches_open_clip_transform() -> None:
    loaded = load_clip(TINY)
    cfg = loaded.preprocess
    pil_tf = open_clip.image_transform(cfg["size"], is_train=False, mean=cfg["mean"], std=cfg["std"])
    native = _frames(1, 64)
    ref = pil_tf(Image.fromarray(native[0].permute(1, 2, 0).numpy()))
    assert torch.allclose(clip_preprocess(native, cfg)[0], ref, atol=1e-5)
    big = _frames(1, 96, seed=1)  # resized: torch's antialiased bicubic vs PIL's, close but not bit-equal
    ref = pil_tf(Image.fromarray(big[0].permute(1, 2, 0).numpy()))
    got = clip_preprocess(big, cfg)[0]
    assert got.shape == ref.shape == (3, 64, 64)
    assert (got - ref).abs().mean() < 0.03


def test_image_embedding_without_text() -> None:
    enc = build_clip_encoder(TINY, text=False)
    frames = _frames(3)
    with torch.no_grad():
        expected = enc.clip_model.encode_image(clip_preprocess(frames, enc.preprocess_cfg))
    out = enc(frames)
    assert out.shape == (3, 64) and enc.output_dim == 64 and enc.input_size == 64
    assert torch.allclose(out, expected, atol=1e-6)


def _by_hand(enc, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(raw image features, raw text features of the 50 prompts), each prompt encoded on its own."""
    tok = open_clip.get_tokenizer(TINY)
    with torch.no_grad():
        img = enc.clip_model.encode_image(clip_preprocess(frames, enc.preprocess_cfg))
        text = torch.cat([enc.clip_model.encode_text(tok([p])) for p in prompts()])
    return img, text


def test_the_default_text_feature_is_the_raw_dot_product_of_the_reference_code() -> None:
    enc = build_clip_encoder(TINY, text=True)
    assert enc.prompts == prompts() and len(enc.prompts) == 50 == len(CLASSES)
    assert enc.text_feature == "similarity" and enc.describe()["text_feature"] == "similarity"
    frames = _frames(4)
    img, text = _by_hand(enc, frames)
    assert torch.allclose(enc.text_features, text, atol=1e-5)  # raw, one row per class in class-list order
    out = enc(frames)
    assert out.shape == (4, 50) and enc.output_dim == 50
    assert torch.allclose(out, img @ text.T, rtol=1e-5, atol=1e-4)  # COLMAN: image_features @ text_features.T


@pytest.mark.parametrize("kind", ["logits", "softmax"])
def test_the_logits_and_their_softmax_use_the_models_own_scale(kind: str) -> None:
    enc = build_clip_encoder(TINY, text=True, text_feature=kind)
    frames = _frames(4)
    img, text = _by_hand(enc, frames)
    cos = torch.nn.functional.normalize(img, dim=-1) @ torch.nn.functional.normalize(text, dim=-1).T
    logits = enc.clip_model.logit_scale.exp() * cos  # the tiny model has no logit_bias
    want = logits if kind == "logits" else torch.softmax(logits, -1)
    out = enc(frames)
    assert torch.allclose(out, want, atol=1e-5)
    if kind == "softmax":
        assert torch.allclose(out.sum(1), torch.ones(4), atol=1e-5) and (out >= 0).all()


def test_the_standardised_feature_reads_the_fine_tuned_checkpoints_statistics(tmp_path) -> None:
    weights = load_clip(TINY).model.state_dict()
    mean, std = torch.linspace(0.01, 0.03, 50), torch.linspace(0.002, 0.004, 50)
    ck = tmp_path / "clip_best.pt"
    stats = {"softmax": {"mean": mean, "std": std}, "frames": 10}
    torch.save({"open_clip_model": TINY, "state_dict": weights, "text_feature_stats": stats}, ck)
    frames = _frames(3)
    probs = build_clip_encoder(checkpoint=str(ck), text=True, text_feature="softmax")(frames)
    out = build_clip_encoder(checkpoint=str(ck), text=True, text_feature="standardised")(frames)
    assert torch.allclose(out, (probs - mean) / std, atol=1e-4)
    old = tmp_path / "old.pt"  # written before the statistics were stored
    torch.save({"open_clip_model": TINY, "state_dict": weights}, old)
    with pytest.raises(CheckpointError, match="has none.*fine-tune again"):
        build_clip_encoder(checkpoint=str(old), text=True, text_feature="standardised")


def test_swapping_two_class_names_swaps_their_outputs() -> None:
    frames = _frames(3)
    base = build_clip_encoder(TINY, text=True)(frames)
    swapped_classes = list(CLASSES)
    i, j = CLASSES.index("Television"), CLASSES.index("Sofa")
    swapped_classes[i], swapped_classes[j] = swapped_classes[j], swapped_classes[i]
    swapped = build_clip_encoder(TINY, text=True, classes=swapped_classes)(frames)
    perm = list(range(50))
    perm[i], perm[j] = j, i
    assert torch.allclose(swapped, base[:, perm], atol=1e-6)
    assert not torch.allclose(swapped, base, atol=1e-6)


def test_clip_is_frozen_and_outside_the_module_tree() -> None:
    enc = build_clip_encoder(TINY, text=True)
    assert list(enc.parameters()) == [] and list(enc.state_dict()) == []
    assert all(not p.requires_grad for p in enc.clip_model.parameters())
    enc.train()
    assert not enc.clip_model.training
    assert not enc(_frames(1)).requires_grad


def test_random_init_is_reproducible_and_leaves_the_global_rng_alone() -> None:
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a = build_clip_encoder(TINY)
    after = torch.rand(1)
    assert torch.equal(before, after)
    b = build_clip_encoder(TINY)
    assert a.fingerprint() == b.fingerprint()
    frames = _frames(2)
    assert torch.equal(a(frames), b(frames))


def test_the_fingerprint_names_the_loaded_weights_whatever_dtype_follows() -> None:
    """A policy moved to another dtype before its first checkpoint must still record the weights it was built from."""
    reference = build_clip_encoder(TINY).fingerprint()
    assert build_clip_encoder(TINY).double().fingerprint() == reference
    moved = build_clip_encoder(TINY).half()
    assert next(moved.clip_model.parameters()).dtype == torch.float16
    assert moved.fingerprint() == reference


def test_repeated_frames_are_encoded_once() -> None:
    enc = build_clip_encoder(TINY, cache_size=8)
    calls = []
    enc.clip_model.visual.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    f = _frames(2)
    enc(torch.stack([f[0], f[0]]))  # both agents see the same frame
    enc(f)
    assert calls == [1, 1]
    assert enc.cache.hits == 2 and enc.cache.misses == 2


def test_local_weights_file_and_colman_checkpoint(tmp_path) -> None:
    other = load_clip(TINY)
    with torch.no_grad():
        for p in other.model.parameters():
            p.add_(0.01)
    frames = _frames(2)
    weights = tmp_path / "weights.pt"
    torch.save(other.model.state_dict(), weights)
    from_file = build_clip_encoder(TINY, pretrained=str(weights))
    assert from_file.origin["clip_pretrained"] == str(weights.resolve())
    with torch.no_grad():
        expected = other.model.encode_image(clip_preprocess(frames, other.preprocess))
    assert torch.allclose(from_file(frames), expected, atol=1e-6)

    ck = tmp_path / "finetuned.pt"
    pre = {"mean": [0.5, 0.5, 0.5], "std": [0.25, 0.25, 0.25]}
    sd = {"module." + k: v for k, v in other.model.state_dict().items()}
    torch.save({"open_clip_model": TINY, "state_dict": sd, "preprocess": pre, "epoch": 3}, ck)
    for enc in (build_clip_encoder("ViT-B-32", checkpoint=str(ck)), build_clip_encoder(TINY, pretrained=str(ck))):
        assert enc.model_name == TINY and enc.preprocess_cfg["mean"] == (0.5, 0.5, 0.5)
        assert enc.fingerprint() == from_file.fingerprint()
        with torch.no_grad():
            expected = other.model.encode_image(clip_preprocess(frames, enc.preprocess_cfg))
        assert torch.allclose(enc(frames), expected, atol=1e-6)


def test_colman_checkpoint_carries_its_own_open_clip_config(tmp_path) -> None:
    cfg = open_clip.get_model_config(TINY)
    weights = load_clip(TINY).model.state_dict()
    ck = tmp_path / "custom.pt"
    torch.save({"open_clip_model": "colman-ckpt-only-config", "open_clip_config": cfg, "state_dict": weights}, ck)
    assert "colman-ckpt-only-config" not in open_clip.list_models()
    enc = build_clip_encoder(checkpoint=str(ck), text=True)
    assert enc.model_name == "colman-ckpt-only-config" and enc.output_dim == 50


def test_bad_weight_sources_give_one_line_errors(tmp_path) -> None:
    with pytest.raises(ConfigError, match="not an open_clip tag"):
        load_clip(TINY, "openai")
    with pytest.raises(ConfigError, match="does not exist"):
        load_clip(TINY, str(tmp_path / "missing.pt"))
    with pytest.raises(ConfigError, match="unknown open_clip model"):
        load_clip("No-Such-Model", "none")
    bad = tmp_path / "bad.pt"
    torch.save({"open_clip_model": TINY, "state_dict": {"nope": torch.zeros(1)}}, bad)
    with pytest.raises(CheckpointError, match="does not fit"):
        load_clip(TINY, checkpoint=str(bad))
    junk = tmp_path / "junk.bin"
    junk.write_bytes(np.arange(100, dtype=np.uint8).tobytes())
    with pytest.raises(DataError, match="could not load CLIP weights"):
        load_clip(TINY, str(junk))


def test_offline_tag_download_says_it_needs_internet(monkeypatch, tmp_path) -> None:
    # conftest sets HF_HUB_OFFLINE=1 and the cache is empty: the hub refuses at once, before ViT-B-32 is built
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path))
    with pytest.raises(DataError, match="needs internet") as info:
        load_clip("ViT-B-32", "openai")
    assert "\n" not in str(info.value)


def test_hidden_clip_follows_module_conversions() -> None:
    enc = build_clip_encoder(TINY, text=True)
    enc(_frames(1))
    assert len(enc.cache) == 1
    enc.share_memory()  # what the A3C trainer does with the shared model: CLIP is shared once, not copied per worker
    assert all(p.is_shared() for p in enc.clip_model.parameters()) and enc.text_features.is_shared()
    enc.double()
    assert next(enc.clip_model.parameters()).dtype == torch.float64 and enc.text_features.dtype == torch.float64
    assert len(enc.cache) == 0  # entries of the old dtype/device are dropped
    assert enc(_frames(1)).shape == (1, 50)
