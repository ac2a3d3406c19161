"""Model checkpoints: bit-exact round trips, self-description, and one-line errors for bad files."""

from __future__ import annotations

import open_clip
import pytest
import torch

from colman.config import ModelConfig
from colman.errors import CheckpointError
from colman.policies import build_model, load_model_checkpoint, save_model_checkpoint

TINY = "colman-tiny-test"


pytestmark = [pytest.mark.usefixtures("tiny_clip"), pytest.mark.numerics]  # registers TINY (tests/conftest.py)


@pytest.mark.parametrize(
    "cfg",
    [
        ModelConfig(head="marginal"),
        ModelConfig(head="sync", mixture=3, comm=False),
        ModelConfig(head="central", encoder="clip", clip_model=TINY),
        ModelConfig(head="sync", encoder="clip", text=True, clip_model=TINY),
    ],
    ids=["cnn-marginal", "cnn-sync3-nocomm", "clip-central", "clipT-sync"],
)
def test_round_trip_is_bit_exact(tmp_path, cfg: ModelConfig) -> None:
    torch.manual_seed(0)
    model = build_model(cfg)
    with torch.no_grad():  # move weights away from their init so a rebuild from scratch could not pass
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.01)
    extra = {"episodes": 12, "optimizer": {"step": torch.tensor(3.0)}, "rng": [torch.get_rng_state()], "note": None}
    path = save_model_checkpoint(tmp_path / "m.pt", model, cfg, extra=extra)
    loaded, cfg2, extra2 = load_model_checkpoint(path)
    assert cfg2 == cfg and type(loaded) is type(model)
    assert loaded.build_info["cnn_channels"] == model.build_info["cnn_channels"]
    a, b = model.state_dict(), loaded.state_dict()
    assert list(a) == list(b) and all(torch.equal(a[k], b[k]) for k in a)
    assert extra2["episodes"] == 12 and torch.equal(extra2["optimizer"]["step"], torch.tensor(3.0))
    frames = torch.randint(0, 256, (2, 2, model.input_size, model.input_size, 3), dtype=torch.uint8)
    with torch.no_grad():
        o1, o2 = model(frames), loaded(frames)
    assert torch.equal(o1.values, o2.values)
    if o1.log_pi is not None:
        assert torch.equal(o1.log_pi, o2.log_pi) and torch.equal(o1.log_alpha, o2.log_alpha)
    else:
        assert torch.equal(o1.log_joint, o2.log_joint)


def test_clip_is_recorded_not_stored(tmp_path) -> None:
    model = build_model(ModelConfig(head="sync", encoder="clip", clip_model=TINY))
    path = save_model_checkpoint(tmp_path / "m.pt", model)
    raw = torch.load(path, weights_only=True)
    assert not any("clip" in k or k.startswith("encoder.") for k in raw["state_dict"])
    assert raw["encoder"]["open_clip_model"] == TINY and raw["encoder"]["clip_pretrained"] == "none"
    assert raw["clip_fingerprint"] == model.encoder.fingerprint()
    loaded, _, _ = load_model_checkpoint(path, overrides={"cache_size": 0})
    assert loaded.encoder.cache.max_entries == 0


def test_a_different_clip_is_refused(tmp_path) -> None:
    model = build_model(ModelConfig(head="sync", encoder="clip", clip_model=TINY))
    path = save_model_checkpoint(tmp_path / "m.pt", model)
    other = open_clip.create_model(TINY)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(1.0)
    weights = tmp_path / "other.pt"
    torch.save(other.state_dict(), weights)
    with pytest.raises(CheckpointError, match="other CLIP weights"):
        load_model_checkpoint(path, overrides={"clip_pretrained": str(weights)})
    load_model_checkpoint(path, overrides={"clip_pretrained": str(weights)}, check_encoder=False)


def _one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_bad_files_raise_checkpoint_error(tmp_path) -> None:
    model = build_model(ModelConfig(head="marginal"))
    good = save_model_checkpoint(tmp_path / "good.pt", model)
    data = good.read_bytes()
    cases = {
        "missing.pt": None,
        "truncated.pt": data[: len(data) // 2],
        "garbage.pt": b"not a checkpoint at all",
    }
    for name, content in cases.items():
        p = tmp_path / name
        if content is not None:
            p.write_bytes(content)
        with pytest.raises(CheckpointError) as err:
            load_model_checkpoint(p)
        assert str(p) in _one_line(err)
    torch.save({"model": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a colman policy checkpoint") as err:
        load_model_checkpoint(tmp_path / "other.pt")
    _one_line(err)
    raw = torch.load(good, weights_only=True)
    raw["model_config"]["head"] = "sync"  # weights of a marginal model under a SYNC description
    torch.save(raw, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match="do not fit") as err:
        load_model_checkpoint(tmp_path / "mismatch.pt")
    _one_line(err)
    raw["model_config"]["bogus"] = 1
    torch.save(raw, tmp_path / "unknown.pt")
    with pytest.raises(CheckpointError, match="cannot be rebuilt"):
        load_model_checkpoint(tmp_path / "unknown.pt")


def test_unsafe_extra_is_refused_before_writing(tmp_path) -> None:
    model = build_model(ModelConfig(head="marginal"))
    path = tmp_path / "m.pt"
    save_model_checkpoint(path, model, extra={"ok": 1})
    before = path.read_bytes()
    with pytest.raises(TypeError, match=r"extra\['bad'\]"):
        save_model_checkpoint(path, model, extra={"bad": object()})
    assert path.read_bytes() == before  # nothing overwritten
