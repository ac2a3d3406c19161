"""The on-disk dataset: shards round-trip, metadata without images, verification catches corruption, adoption."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colman.data import dataset as ds
from colman.data.reader import ImageStore, open_index
from colman.data.synthetic import write_synthetic_dataset
from colman.errors import DataError


def _frames(n: int = 5, size: int = 16, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["raw", "png"])
def test_shard_round_trip(tmp_path, encoding):
    frames = _frames()
    metas = [{"key": f"S/p{i:05d}/t00", "target": [[0, 1.0]]} for i in range(len(frames))]
    entry = ds.write_shard(tmp_path, "FloorPlan201", 3, frames, metas, encoding=encoding, extra={"objects": []})
    assert entry["name"] == "FloorPlan201-0003" and entry["frames"] == 5
    meta = ds.read_shard_meta(tmp_path, entry)
    assert meta["frames"] == metas and meta["objects"] == []
    np.testing.assert_array_equal(ds.load_shard_images(tmp_path, meta), frames)
    assert ds.sha256_file(tmp_path / "shards" / entry["images"]["file"]) == entry["images"]["sha256"]
    assert not list((tmp_path / "shards").glob("*.tmp")), "temporary files must not remain"


def test_raw_shard_is_a_memory_mappable_npy(tmp_path):
    frames = _frames(3)
    entry = ds.write_shard(tmp_path, "FloorPlan201", 0, frames, [{"target": []}] * 3)
    arr = np.load(tmp_path / "shards" / entry["images"]["file"], mmap_mode="r")
    assert isinstance(arr, np.memmap) and arr.shape == (3, 16, 16, 3)


def test_metadata_and_index_need_no_images(tmp_path):
    root = write_synthetic_dataset(tmp_path / "d", scenes=3, frames_per_scene=10, frames_per_shard=4)
    for p in (root / "shards").glob("*.npy"):
        p.unlink()  # the index is built from metadata alone
    idx = open_index(root, verify=False)
    assert len(idx) == 30 and idx.targets.shape == (30, 50)
    np.testing.assert_allclose(idx.targets.sum(axis=1), 1.0, atol=1e-6)
    assert set(idx.counts().values()) == {10}  # 3 scenes, one per split


def test_verify_ok_and_counts(tmp_path):
    root = write_synthetic_dataset(tmp_path / "d", scenes=3, frames_per_scene=10, frames_per_shard=4)
    rep = ds.verify_dataset(root)
    assert rep.ok and rep.complete and rep.shards == 9 and rep.frames == 30
    m = ds.read_manifest(root)
    assert m["counts"]["frames"] == 30 and m["counts"]["by_scene"]["FloorPlan201"] == 10


def test_flipped_byte_is_reported_and_refused(tmp_path):
    root = write_synthetic_dataset(tmp_path / "d", scenes=3, frames_per_scene=8, frames_per_shard=8)
    victim = root / "shards" / "FloorPlan202-0000.npy"
    data = bytearray(victim.read_bytes())
    data[-100] ^= 0xFF
    victim.write_bytes(bytes(data))
    rep = ds.verify_dataset(root)
    assert not rep.ok and len(rep.problems) == 1
    assert "FloorPlan202-0000" in rep.problems[0] and "sha256" in rep.problems[0]
    assert ds.verify_dataset(root, checksums=False).ok  # same size: only the checksum sees it
    with pytest.raises(DataError, match="corrupted.*FloorPlan202-0000"):
        open_index(root)


def test_truncated_missing_and_bad_json(tmp_path):
    root = write_synthetic_dataset(tmp_path / "d", scenes=3, frames_per_scene=8, frames_per_shard=8)
    sh = root / "shards"
    sh.joinpath("FloorPlan201-0000.npy").write_bytes(sh.joinpath("FloorPlan201-0000.npy").read_bytes()[:-10])
    sh.joinpath("FloorPlan202-0000.json").unlink()
    problems = ds.verify_dataset(root).problems
    assert any("FloorPlan201-0000" in p and "bytes" in p for p in problems)
    assert any("FloorPlan202-0000" in p and "missing" in p for p in problems)


def test_adopt_only_complete_shards(tmp_path):
    frames = _frames(4)
    entry = ds.write_shard(tmp_path, "FloorPlan201", 0, frames, [{"target": []}] * 4)
    assert ds.adopt_shard(tmp_path, "FloorPlan201-0000") == entry
    # images without metadata: an unfinished shard, never adopted
    (tmp_path / "shards" / "FloorPlan201-0001.npy").write_bytes(b"partial")
    assert ds.adopt_shard(tmp_path, "FloorPlan201-0001") is None
    # metadata whose images changed: not adopted
    img = tmp_path / "shards" / "FloorPlan201-0000.npy"
    img.write_bytes(img.read_bytes()[:-1] + b"\x00")
    assert ds.adopt_shard(tmp_path, "FloorPlan201-0000") is None


def test_manifest_errors_are_clear(tmp_path):
    with pytest.raises(DataError, match="not a colman dataset"):
        ds.read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DataError, match="not a colman CLIP dataset"):
        ds.read_manifest(tmp_path)


def test_image_store_random_access_matches_shards(tmp_path, monkeypatch):
    monkeypatch.setattr(ImageStore, "MAX_OPEN", 1)  # every shard switch closes and reopens a memory map
    for encoding in ("raw", "png"):
        root = write_synthetic_dataset(
            tmp_path / encoding, scenes=3, frames_per_scene=6, frames_per_shard=4, image_format=encoding
        )
        idx = open_index(root)
        rows = np.array([5, 0, 17, 9])
        got = ImageStore(idx).get(rows)
        for j, r in enumerate(rows):
            entry = idx.manifest["shards"][idx.shard[r]]
            want = ds.load_shard_images(root, ds.read_shard_meta(root, entry))[idx.local[r]]
            np.testing.assert_array_equal(got[j], want)
