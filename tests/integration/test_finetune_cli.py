"""colman finetune-clip end to end on a small synthetic dataset with a tiny open_clip config."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from colman.cli.app import main
from colman.data.synthetic import write_synthetic_dataset

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

TINY = {"embed_dim": 32, "vision_cfg": {"image_size": 32, "layers": 2, "width": 32, "patch_size": 8, "head_width": 16},
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 2}}  # fmt: skip


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("ft")
    cfg = root / "colman-test-tiny.json"
    cfg.write_text(json.dumps(TINY))
    data = write_synthetic_dataset(root / "data", scenes=5, frames_per_scene=48)
    return root, cfg, data


def _args(root, cfg, data, name, *extra):
    return ["finetune-clip", "--data", str(data), "--model", str(cfg), "--runs-dir", str(root / "runs"),
            "--name", name, "--no-emissions", "--batch-size", "16", "--lr", "3e-3", *extra]  # fmt: skip


def test_finetune_learns_and_writes_a_loadable_checkpoint(setup):
    root, cfg, data = setup
    assert main(_args(root, cfg, data, "learn", "--epochs", "8", "--freeze", "1")) == 0
    run = root / "runs" / "learn"
    m = json.loads((run / "metrics.json").read_text())
    losses = [h["train/loss"] for h in m["history"]]
    assert losses[-1] < losses[0] - 0.5
    assert m["val"]["map"] > m["initial"]["val"]["map"] + 0.1  # beats the random-init model it started from
    assert m["timing"]["cached"] is True and 0 <= m["test"]["top1"] <= 1
    assert (run / "config.json").is_file() and list((run / "tb").iterdir())
    ck = torch.load(run / "clip_best.pt", map_location="cpu", weights_only=True)
    for key in ("open_clip_model", "state_dict", "preprocess", "classes", "prompts", "open_clip_config", "metrics"):
        assert key in ck
    assert ck["open_clip_model"] == "colman-test-tiny" and ck["preprocess"]["size"] == 32 and len(ck["classes"]) == 50
    assert ck["prompts"][7] == "a photo of a television" and ck["data"]["manifest_sha256"]
    assert ck["epoch"] == m["best_epoch"] and ck["complete"] is True and ck["epochs"] == 8
    # the policy's CLIP encoder loads it (colman train --encoder clip --clip-checkpoint PATH)
    from colman.encoders.clip_load import load_clip

    loaded = load_clip("ViT-B-32", checkpoint=str(run / "clip_best.pt"))
    assert loaded.model_name == "colman-test-tiny" and loaded.preprocess["size"] == 32
    for k, v in loaded.model.state_dict().items():
        torch.testing.assert_close(v, ck["state_dict"][k])
    assert set(m["val"]["map_groups"]) == {"television", "liftable", "surfaces"}
    assert m["logit_scale"] == pytest.approx(float(loaded.model.logit_scale))


def test_the_checkpoint_holds_the_train_split_statistics_of_the_text_features(setup):
    """What --text-feature standardised divides by: each class's mean and std of the policy's own softmax feature
    over the train frames, recomputed here through the policy's encoder."""
    from colman.data.reader import ImageStore, open_index
    from colman.encoders.clip import build_clip_encoder

    root, cfg, data = setup
    assert main(_args(root, cfg, data, "stats", "--epochs", "1", "--freeze", "1")) == 0
    path = root / "runs" / "stats" / "clip_best.pt"
    stats = torch.load(path, map_location="cpu", weights_only=True)["text_feature_stats"]
    index = open_index(str(data))
    rows = index.indices("train")
    assert stats["frames"] == len(rows)
    frames = torch.from_numpy(ImageStore(index).get(rows)).permute(0, 3, 1, 2).contiguous()
    for kind in ("similarity", "logits", "softmax"):
        feats = build_clip_encoder(checkpoint=str(path), text=True, text_feature=kind, cache_size=0)(frames)
        torch.testing.assert_close(stats[kind]["mean"], feats.mean(0), rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(stats[kind]["std"], feats.std(0, correction=0), rtol=1e-3, atol=1e-6)
    out = build_clip_encoder(checkpoint=str(path), text=True, text_feature="standardised", cache_size=0)(frames)
    torch.testing.assert_close(out.mean(0), torch.zeros(50), rtol=0, atol=1e-3)  # per class: mean 0, std 1
    torch.testing.assert_close(out.std(0, correction=0), torch.ones(50), rtol=0, atol=1e-2)


def test_cached_trunk_trains_the_same_function_as_the_plain_loop(setup):
    root, cfg, data = setup
    hist = {}
    for name, extra in (("cached", []), ("plain", ["--no-cache"])):
        assert main(_args(root, cfg, data, name, "--epochs", "2", "--freeze", "1", *extra)) == 0
        hist[name] = json.loads((root / "runs" / name / "metrics.json").read_text())
    assert hist["cached"]["timing"]["cached"] and not hist["plain"]["timing"]["cached"]
    for a, b in zip(hist["cached"]["history"], hist["plain"]["history"], strict=True):
        assert a["train/loss"] == pytest.approx(b["train/loss"], abs=1e-4)
    assert hist["cached"]["test"]["loss"] == pytest.approx(hist["plain"]["test"]["loss"], abs=1e-4)


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "colman.cli.app", *args], capture_output=True, text=True, env=env, timeout=300
    )


def _one_line_error(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr + r.stdout, r.stderr
    return lines[0]


def test_corrupted_dataset_is_refused(setup, tmp_path):
    root, cfg, _ = setup
    data = write_synthetic_dataset(tmp_path / "bad", scenes=3, frames_per_scene=8, frames_per_shard=8)
    shard = data / "shards" / "FloorPlan203-0000.npy"
    raw = bytearray(shard.read_bytes())
    raw[200] ^= 0x01
    shard.write_bytes(bytes(raw))
    line = _one_line_error(_cli(*_args(tmp_path, cfg, data, "refused", "--epochs", "1")))
    assert "corrupted" in line and "FloorPlan203-0000" in line and "--verify" in line
    assert not (tmp_path / "runs" / "refused").exists()
    line = _one_line_error(_cli("collect", "--verify", str(data)))
    assert "FloorPlan203-0000" in line and "sha256" in line


def test_missing_data_and_offline_openai_fail_in_one_line(setup, tmp_path):
    root, cfg, data = setup
    assert "--data" in _one_line_error(_cli("finetune-clip", "--runs-dir", str(tmp_path), "--no-emissions"))
    line = _one_line_error(
        _cli(*_args(tmp_path, "ViT-B-32", data, "openai", "--pretrained", "openai", "--epochs", "1"))
    )
    assert "internet" in line and "--pretrained" in line
    assert not (tmp_path / "runs" / "openai").exists()


def test_existing_run_name_and_a_file_as_data_are_one_line_errors(setup, tmp_path, capsys):
    """finetune-clip has no --resume: a taken --name must not tell the user to pass one; a file as --data is not
    'missing'."""
    root, cfg, data = setup
    taken = tmp_path / "runs" / "taken"
    taken.mkdir(parents=True)
    (taken / "config.json").write_text("{}")
    assert main(_args(tmp_path, cfg, data, "taken", "--epochs", "1")) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--resume" not in err and "--pretrained" not in err  # it has no model
    assert sorted(p.name for p in taken.iterdir()) == ["config.json"]
    (taken / "clip_best.pt").write_bytes(b"a model")
    assert main(_args(tmp_path, cfg, data, "taken", "--epochs", "1")) == 2
    assert f"--pretrained {taken / 'clip_best.pt'}" in capsys.readouterr().err
    assert main(_args(tmp_path, cfg, data / "manifest.json", "file", "--epochs", "1")) == 2
    err = capsys.readouterr().err
    assert "not a folder" in err and not (tmp_path / "runs" / "file").exists()


def test_an_unfinished_dataset_is_named_as_such(setup, tmp_path, capsys):
    root, cfg, _ = setup
    data = write_synthetic_dataset(tmp_path / "part", scenes=3, frames_per_scene=8, frames_per_shard=8)
    m = json.loads((data / "manifest.json").read_text())
    m["complete"] = False  # as an interrupted colman collect leaves it
    (data / "manifest.json").write_text(json.dumps(m))
    assert main(_args(tmp_path, cfg, data, "part", "--epochs", "1")) == 0
    notes = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("note:")]
    assert len(notes) == 1 and "unfinished" in notes[0] and "colman collect" in notes[0]


def test_interrupt_while_scoring_the_best_model_keeps_it(setup, tmp_path, monkeypatch):
    """Ctrl-C/SIGTERM after the last epoch, while the best model's val/test scores are computed (minutes for a big
    split), used to lose the whole training: the best state was only in memory."""
    import colman.finetune.clip as ft

    root, cfg, data = setup
    real, calls = ft.evaluate, []

    def evaluate(*a, **kw):
        calls.append(1)
        if len(calls) == 4:  # start model, epoch 1, epoch 2, then the best model's val: interrupted
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(ft, "evaluate", evaluate)
    assert main(_args(tmp_path, cfg, data, "late", "--epochs", "2", "--freeze", "1")) == 130
    ck = torch.load(tmp_path / "runs" / "late" / "clip_best.pt", map_location="cpu", weights_only=True)
    rows = [json.loads(ln) for ln in (tmp_path / "runs" / "late" / "metrics.jsonl").read_text().splitlines()]
    val = {r["step"]: r["val/loss"] for r in rows if "val/loss" in r and r["step"] > 0}
    assert ck["epoch"] == min(val, key=val.get) and ck["metrics"]["val"]["loss"] == pytest.approx(min(val.values()))
    # an interim save has no text-feature statistics: it says so, and the standardised feature names the cause
    assert ck["complete"] is False and "text_feature_stats" not in ck
    from colman.encoders.clip import build_clip_encoder
    from colman.errors import CheckpointError

    path = str(tmp_path / "runs" / "late" / "clip_best.pt")
    with pytest.raises(CheckpointError, match="interrupted run .* run finetune-clip to the end"):
        build_clip_encoder(checkpoint=path, text=True, text_feature="standardised")
    build_clip_encoder(checkpoint=path, text=True)  # the default feature needs no statistics


def test_a_file_backed_trunk_cache_gives_the_same_run_and_is_removed(setup, tmp_path, monkeypatch):
    """Above 4 GiB the trunk cache is a memory-mapped file in the run directory (ViT-B-32 tokens of 400k frames
    are tens of GB): it must train the same and not be left behind."""
    import colman.finetune.clip as ft

    root, cfg, data = setup
    assert main(_args(tmp_path, cfg, data, "mem", "--epochs", "1", "--freeze", "1")) == 0
    monkeypatch.setattr(ft, "_MEMORY_CACHE_BYTES", 0)
    assert main(_args(tmp_path, cfg, data, "file", "--epochs", "1", "--freeze", "1")) == 0
    runs = tmp_path / "runs"
    a, b = (json.loads((runs / n / "metrics.json").read_text()) for n in ("mem", "file"))
    assert a["test"]["loss"] == pytest.approx(b["test"]["loss"], abs=1e-6)
    assert not (runs / "file" / "cache").exists()


def test_the_start_model_is_kept_when_no_epoch_beats_it(setup, capsys):
    root, cfg, data = setup
    assert main(_args(root, cfg, data, "good", "--epochs", "8", "--freeze", "1")) == 0  # a start model worth keeping
    capsys.readouterr()
    args = _args(root, cfg, data, "worse", "--epochs", "2", "--freeze", "1", "--pretrained",
                 str(root / "runs" / "good" / "clip_best.pt"))  # fmt: skip
    args[args.index("--lr") + 1] = "10"  # steps this size wreck it
    assert main(args) == 0
    assert "holds the start model (epoch 0)" in " ".join(capsys.readouterr().out.split())
    run = root / "runs" / "worse"
    m = json.loads((run / "metrics.json").read_text())
    assert m["best_epoch"] == 0 and all(not h["val/loss"] < m["initial"]["val"]["loss"] for h in m["history"])
    ck = torch.load(run / "clip_best.pt", map_location="cpu", weights_only=True)
    assert ck["epoch"] == 0 and ck["metrics"]["val"]["loss"] == pytest.approx(m["initial"]["val"]["loss"])
    start = torch.load(root / "runs" / "good" / "clip_best.pt", map_location="cpu", weights_only=True)
    for k, v in start["state_dict"].items():  # the start model's weights, unchanged
        torch.testing.assert_close(ck["state_dict"][k], v)


def test_the_trunk_cache_says_what_it_costs_before_the_long_part(setup, capsys):
    root, cfg, data = setup
    assert main(_args(root, cfg, data, "cost", "--epochs", "1", "--freeze", "1")) == 0
    out = capsys.readouterr().out
    line = next((x for x in out.splitlines() if x.startswith("caching the frozen trunk")), out)
    assert line.startswith("caching the frozen trunk of 240 frames: about ") and line.endswith(" frames/s"), line
    assert out.index(line) < out.index("trunk cache of 240 frames")  # before the cache is done
