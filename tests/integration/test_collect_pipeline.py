"""colman collect on the embedded simulator: collect -> verify -> finetune; exact resume; bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from colman.cli.app import main
from colman.config.collect import CollectConfig
from colman.config.sim import SimConfig
from colman.data import dataset as ds
from colman.data.collect import collect_dataset

SCENES = "FloorPlan201,FloorPlan202,FloorPlan203"
TINY = {"embed_dim": 32, "vision_cfg": {"image_size": 32, "layers": 2, "width": 32, "patch_size": 8, "head_width": 16},
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 2}}  # fmt: skip


def _cfg(**kw) -> CollectConfig:
    base = dict(scenes=SCENES, positions_per_scene=4, shard_positions=2, frame_size=32, serial=True, progress=False)
    return CollectConfig(**{**base, **kw})


def _shards(root) -> list[tuple[str, str, str]]:
    return [(e["name"], e["images"]["sha256"], e["meta"]["sha256"]) for e in ds.read_manifest(root)["shards"]]


@pytest.fixture(scope="module")
def serial_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("collect") / "serial"
    res = collect_dataset(_cfg(), SimConfig(), seed=1, out=out, log=lambda s: None)
    assert res.complete and res.frames_new == res.frames_total == 3 * 4 * 12
    return out


def test_frames_and_labels(serial_dataset):
    m = ds.read_manifest(serial_dataset)
    assert m["counts"]["shards"] == 6 and m["counts"]["by_split"] == {"train": 48, "val": 48, "test": 48}
    meta = ds.read_shard_meta(serial_dataset, m["shards"][0])
    images = ds.load_shard_images(serial_dataset, meta)
    assert images.shape == (24, 32, 32, 3) and images.std() > 5  # rendered rooms, not blank frames
    f = meta["frames"][5]
    assert len(f["agents"]) == 2 and f["agents"][1] == meta["static_agent"]
    assert [g["turn"] for g in meta["frames"][:12]] == list(range(12))
    rotations = [g["agents"][0]["rotation"] for g in meta["frames"][:12]]
    assert rotations == [30.0 * k for k in range(12)]  # 12 headings 30 degrees apart at one position
    assert sum(s for _, s in f["target"]) == pytest.approx(1.0, abs=1e-5)
    assert all(0 < o["fraction"] <= 1 and len(o["box"]) == 4 for o in f["in_view"])
    assert any(o["aabb"]["size"] for o in meta["objects"])


def test_interrupted_collection_resumes_exactly(serial_dataset, tmp_path):
    out = tmp_path / "resumed"
    seen = []

    def stop_after_two(msg):
        if msg[0] == "shard":
            seen.append(msg[1]["name"])
            if len(seen) == 2:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        collect_dataset(_cfg(), SimConfig(), seed=1, out=out, on_event=stop_after_two, log=lambda s: None)
    m = ds.read_manifest(out)
    assert [e["name"] for e in m["shards"]] == seen and not m["complete"]
    assert not ds.verify_dataset(out).complete
    # a crash after a shard's files but before the manifest: the shard must be adopted, not rewritten
    m["shards"] = m["shards"][:1]
    ds.write_manifest(out, m)
    # and a crash half-way through writing images: that shard must be rewritten
    (out / "shards" / "FloorPlan203-0001.npy").write_bytes(b"half a shard")
    (out / "shards" / ".FloorPlan203-0000.npy.x1y2.tmp").write_bytes(b"temporary file of a killed writer")
    kept = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for n in seen for p in (out / "shards").glob(n + ".*")}
    res = collect_dataset(_cfg(), SimConfig(), seed=1, out=out, log=lambda s: None)
    assert res.complete and res.frames_new == 144 - 48
    assert _shards(out) == _shards(serial_dataset)  # same shards, same bytes: no duplicate, no hole
    assert {
        p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "shards").iterdir() if p.name in kept
    } == kept
    rep = ds.verify_dataset(out)
    assert rep.ok and not rep.notes  # the temporary file is gone, nothing unreferenced is left
    again = collect_dataset(_cfg(), SimConfig(), seed=1, out=out, log=lambda s: None)
    assert again.frames_new == 0 and again.complete


def test_cli_parallel_collect_verify_finetune(serial_dataset, tmp_path, capsys):
    out, runs = tmp_path / "par", tmp_path / "runs"
    common = ["--runs-dir", str(runs), "--no-emissions"]
    args = ["collect", "--scenes", SCENES, "--positions-per-scene", "4", "--shard-positions", "2", "--size", "32",
            "--workers", "2", "--no-progress", "--seed", "1", "--out", str(out), "--name", "c", *common]  # fmt: skip
    assert main(args) == 0
    assert _shards(out) == _shards(serial_dataset)  # two workers write the very same dataset as one
    run = runs / "c"
    assert json.loads((run / "collect.json").read_text())["frames_new"] == 144 and (run / "config.json").is_file()
    assert main(["collect", "--verify", str(out)]) == 0
    assert "ok, 6 shards, 144 frames" in capsys.readouterr().out
    cfg = tmp_path / "colman-test-tiny.json"
    cfg.write_text(json.dumps(TINY))
    ft = ["finetune-clip", "--data", str(out), "--model", str(cfg), "--freeze", "1", "--epochs", "6", "--lr", "3e-3",
          "--batch-size", "16", "--name", "f", *common]  # fmt: skip
    assert main(ft) == 0
    metrics = json.loads((runs / "f" / "metrics.json").read_text())
    losses = [h["train/loss"] for h in metrics["history"]]
    assert losses[-1] < losses[0]
    assert metrics["val"]["map"] > metrics["initial"]["val"]["map"]
    # a corrupted shard: --verify reports it, finetune-clip refuses it
    shard = out / "shards" / "FloorPlan202-0001.npy"
    raw = bytearray(shard.read_bytes())
    raw[-5] ^= 0x10
    shard.write_bytes(bytes(raw))
    assert main(["collect", "--verify", str(out)]) == 2
    assert "FloorPlan202-0001" in capsys.readouterr().err
    assert main([*(a if a != "f" else "g" for a in ft)]) == 2
    assert "corrupted" in capsys.readouterr().err and not (runs / "g").exists()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "colman.cli.app", *args], capture_output=True, text=True, timeout=120, env=os.environ
    )


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--scenes", "Kitchen1"], "unknown scene"),
        (["--turns", "7"], "--turns"),
        (["--agents", "1"], "two agents"),
        (["--scenes", "FloorPlan201,FloorPlan202"], "--split-by image"),
    ],
)
def test_bad_collect_options_one_line(tmp_path, extra, needle):
    r = _cli("collect", "--out", str(tmp_path / "d"), "--runs-dir", str(tmp_path / "runs"), "--no-emissions", *extra)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "d").exists() and not (tmp_path / "runs").exists()


def test_resume_with_other_options_and_foreign_folder_are_refused(serial_dataset, tmp_path):
    before = (serial_dataset / "manifest.json").read_bytes()
    with pytest.raises(Exception, match="positions_per_scene differ"):
        collect_dataset(_cfg(positions_per_scene=5), SimConfig(), seed=1, out=serial_dataset, log=lambda s: None)
    assert (serial_dataset / "manifest.json").read_bytes() == before
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(Exception, match="not a colman dataset"):
        collect_dataset(_cfg(), SimConfig(), seed=1, out=foreign, log=lambda s: None)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


def test_one_collection_per_folder(serial_dataset, tmp_path):
    import fcntl

    out = tmp_path / "busy"
    out.mkdir()
    with open(out / ".collect.lock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running collect holds it
        with pytest.raises(Exception, match="being collected by another"):
            collect_dataset(_cfg(), SimConfig(), seed=1, out=out, log=lambda s: None)
    assert [p.name for p in out.iterdir()] == [".collect.lock"]


class _FailsAt:
    """An embedded backend that fails, as a crashing simulator would, when it loads ``scene`` (None: on start)."""

    def __init__(self, scene: str | None, sim: SimConfig) -> None:
        from colman.errors import BackendError
        from colman.sim import make_backend

        if scene is None:
            raise BackendError("the simulator did not start (test)")
        self.scene, self.inner = scene, make_backend(sim)

    def reset(self, scene, *a, **kw):
        from colman.errors import BackendError

        if scene == self.scene:
            raise BackendError(f"the simulator crashed loading {scene} (test)")
        return self.inner.reset(scene, *a, **kw)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_backend_that_fails_before_any_shard_leaves_no_dataset(tmp_path, monkeypatch):
    """A simulator that cannot start left a manifest of nothing, which then refused other settings in that --out."""
    from colman.data import collect as collect_mod
    from colman.errors import BackendError

    monkeypatch.setattr(collect_mod, "_make_backend", lambda sim: _FailsAt(None, sim))
    out = tmp_path / "ds"
    with pytest.raises(BackendError, match="did not start"):
        collect_dataset(_cfg(), SimConfig(), seed=1, out=out, log=lambda s: None)
    assert not out.exists()
    existing = tmp_path / "mine"  # a folder the user made is never removed, even empty
    existing.mkdir()
    with pytest.raises(BackendError):
        collect_dataset(_cfg(), SimConfig(), seed=1, out=existing, log=lambda s: None)
    assert existing.is_dir()


def test_a_backend_that_fails_after_some_shards_keeps_them_for_a_resume(serial_dataset, tmp_path, monkeypatch):
    from colman.data import collect as collect_mod
    from colman.errors import BackendError

    monkeypatch.setattr(collect_mod, "_make_backend", lambda sim: _FailsAt("FloorPlan202", sim))
    out = tmp_path / "ds"
    with pytest.raises(BackendError, match="crashed loading FloorPlan202"):
        collect_dataset(_cfg(), SimConfig(), seed=1, out=out, log=lambda s: None)
    kept = [e["scene"] for e in ds.read_manifest(out)["shards"]]
    assert kept == ["FloorPlan201", "FloorPlan201"]
    monkeypatch.undo()
    res = collect_dataset(_cfg(), SimConfig(), seed=1, out=out, log=lambda s: None)
    assert res.complete and _shards(out) == _shards(serial_dataset)  # the resume ends where a clean run does
