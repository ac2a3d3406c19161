"""The on-disk CLIP dataset: sharded frames, per-shard metadata, one manifest with counts and checksums.

Layout of a dataset folder::

    DIR/manifest.json            what was collected (plan), the split, every finished shard with sha256, counts
    DIR/shards/<scene>-<k>.npy   raw frames of shard k of a scene: one uint8 array (N, H, W, 3), memory-mappable
    DIR/shards/<scene>-<k>.png.bin   (--image-format png) the shard's PNG files back to back; offsets in the meta
    DIR/shards/<scene>-<k>.json  the shard's metadata: scene objects with 3D boxes, agent poses, per-frame labels

Designed for 400k+ frames: a shard holds a few hundred frames (no one-file-per-image explosion), the metadata is
plain JSON readable without touching the images, and every file is written atomically.

A shard is committed in two atomic steps: images first, then the metadata file, which records the images'
sha256. A metadata file therefore exists only for a finished shard; a crash leaves at most an images file without
metadata, which a resumed collection rewrites. A shard whose metadata exists is never rewritten: if the crash
came after the metadata but before the manifest was updated, the shard is checked and adopted as it is.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from colman.errors import DataError
from colman.tracking.atomic import atomic_open, atomic_write_json

FORMAT = "colman-clip-dataset"
VERSION = 1
MANIFEST = "manifest.json"
SHARDS = "shards"


def sha256_file(path: str | os.PathLike[str], chunk: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def shard_name(scene: str, index: int) -> str:
    return f"{scene}-{index:04d}"


def _image_suffix(encoding: str) -> str:
    return ".npy" if encoding == "raw" else ".png.bin"


# ---- writing ------------------------------------------------------------------------------------------------------
def encode_png(frame: np.ndarray, level: int = 1) -> bytes:
    """One frame as PNG bytes (zlib level 1: fast, and still much smaller than raw for the embedded rooms)."""
    buf = io.BytesIO()
    Image.fromarray(frame).save(buf, format="PNG", compress_level=level)
    return buf.getvalue()


def write_shard(
    root: str | os.PathLike[str],
    scene: str,
    index: int,
    frames: np.ndarray,
    frame_meta: Sequence[Mapping[str, Any]],
    *,
    encoding: str = "raw",
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write one finished shard (images, then metadata, each atomically) and return its manifest entry.

    frames: uint8 (N, H, W, 3); frame_meta: one dict per frame; extra: shard-level metadata (scene objects, ...).
    """
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 (N, H, W, 3), got {frames.dtype} {frames.shape}")
    if len(frame_meta) != len(frames):
        raise ValueError(f"{len(frames)} frames but {len(frame_meta)} metadata rows")
    shards = Path(root) / SHARDS
    name = shard_name(scene, index)
    img_path = shards / (name + _image_suffix(encoding))
    meta: dict[str, Any] = {"format": FORMAT, "version": VERSION, "shard": name, "scene": scene, "index": index}
    h = hashlib.sha256()
    with atomic_open(img_path, "wb") as fh:
        if encoding == "raw":
            buf = io.BytesIO()
            np.lib.format.write_array_header_1_0(
                buf, {"descr": "|u1", "fortran_order": False, "shape": tuple(frames.shape)}
            )
            for block in (buf.getvalue(), np.ascontiguousarray(frames).data):
                fh.write(block)
                h.update(block)
            meta["shape"] = list(frames.shape)
        elif encoding == "png":
            offsets, pos = [], 0
            for frame in frames:
                blob = encode_png(frame)
                fh.write(blob)
                h.update(blob)
                offsets.append([pos, len(blob)])
                pos += len(blob)
            meta["shape"] = list(frames.shape)
            meta["png_offsets"] = offsets
        else:
            raise ValueError(f"unknown image encoding {encoding!r}")
    meta["images"] = {
        "file": img_path.name,
        "encoding": encoding,
        "bytes": img_path.stat().st_size,
        "sha256": h.hexdigest(),
    }
    meta.update(dict(extra or {}))
    meta["frames"] = [dict(m) for m in frame_meta]
    meta_path = shards / (name + ".json")
    text = json.dumps(meta, separators=(",", ":")).encode("utf-8")
    with atomic_open(meta_path, "wb") as fh:
        fh.write(text)
    return _entry(meta, meta_path, hashlib.sha256(text).hexdigest(), len(text))


def _entry(meta: Mapping[str, Any], meta_path: Path, meta_sha: str, meta_bytes: int) -> dict[str, Any]:
    return {
        "name": meta["shard"],
        "scene": meta["scene"],
        "index": int(meta["index"]),
        "frames": len(meta["frames"]),
        "images": {k: meta["images"][k] for k in ("file", "bytes", "sha256")},
        "meta": {"file": meta_path.name, "bytes": meta_bytes, "sha256": meta_sha},
    }


def adopt_shard(root: str | os.PathLike[str], name: str) -> dict[str, Any] | None:
    """The manifest entry of a shard whose files are complete and consistent, or None (then it must be rewritten).

    Used on resume for shards finished after the manifest was last written; the files are checked, never changed.
    """
    shards = Path(root) / SHARDS
    meta_path = shards / f"{name}.json"
    if not meta_path.is_file():
        return None
    try:
        text = meta_path.read_bytes()
        meta = json.loads(text)
        img = shards / meta["images"]["file"]
        if not img.is_file() or img.stat().st_size != meta["images"]["bytes"]:
            return None
        if sha256_file(img) != meta["images"]["sha256"]:
            return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return _entry(meta, meta_path, hashlib.sha256(text).hexdigest(), len(text))


# ---- the manifest -------------------------------------------------------------------------------------------------
def read_manifest(root: str | os.PathLike[str]) -> dict[str, Any]:
    p = Path(root) / MANIFEST
    if not p.is_file():
        raise DataError(f"{root} is not a colman dataset (no {MANIFEST}); give a folder written by colman collect")
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"{p} is unreadable ({e}); the dataset is damaged, collect it again") from None
    if m.get("format") != FORMAT:
        raise DataError(f"{p} is not a colman CLIP dataset manifest (format {m.get('format')!r})")
    if int(m.get("version", 0)) > VERSION:
        raise DataError(f"{p} has format version {m.get('version')}, newer than this colman reads ({VERSION}); upgrade")
    return m


def summarise(manifest: dict[str, Any]) -> dict[str, Any]:
    """Recompute the manifest's counts from its shard list (kept in the file for humans and quick checks)."""
    by_scene: dict[str, int] = {}
    for e in manifest["shards"]:
        by_scene[e["scene"]] = by_scene.get(e["scene"], 0) + int(e["frames"])
    counts = {
        "shards": len(manifest["shards"]),
        "frames": sum(by_scene.values()),
        "by_scene": dict(sorted(by_scene.items())),
    }
    split = manifest.get("split") or {}
    if split.get("by") == "scene":
        counts["by_split"] = {
            s: sum(by_scene.get(sc, 0) for sc in split["scenes"][s]) for s in ("train", "val", "test")
        }
    return counts


def write_manifest(root: str | os.PathLike[str], manifest: dict[str, Any]) -> None:
    manifest["shards"] = sorted(manifest["shards"], key=lambda e: (e["scene"], e["index"]))
    manifest["counts"] = summarise(manifest)
    atomic_write_json(Path(root) / MANIFEST, manifest)


def manifest_digest(root: str | os.PathLike[str]) -> str:
    """sha256 of the manifest file: names exactly which data a model was trained on."""
    return sha256_file(Path(root) / MANIFEST)


# ---- verification -------------------------------------------------------------------------------------------------
@dataclass
class VerifyReport:
    root: Path
    shards: int = 0
    frames: int = 0
    complete: bool = False
    problems: list[str] = field(default_factory=list)  # corruption: the dataset must not be used as it is
    notes: list[str] = field(default_factory=list)  # harmless: leftovers of an interrupted run, unfinished

    @property
    def ok(self) -> bool:
        return not self.problems


def verify_dataset(root: str | os.PathLike[str], *, checksums: bool = True) -> VerifyReport:
    """Check every shard against the manifest: files present, sizes, sha256 (unless ``checksums=False``),
    metadata readable and consistent with the images (frame counts, shapes, PNG offsets), counts."""
    root = Path(root)
    manifest = read_manifest(root)
    rep = VerifyReport(root=root, complete=bool(manifest.get("complete")))
    shards_dir = root / SHARDS
    referenced: set[str] = set()
    for e in manifest["shards"]:
        name = e["name"]
        referenced.update({e["images"]["file"], e["meta"]["file"]})
        problem = _check_entry(shards_dir, e, checksums)
        if problem:
            rep.problems.append(f"shard {name}: {problem}")
            continue
        rep.shards += 1
        rep.frames += int(e["frames"])
    counts = summarise(manifest)
    if manifest.get("counts", {}).get("frames") != counts["frames"]:
        rep.problems.append(
            f"manifest counts say {manifest.get('counts', {}).get('frames')} frames, shards hold {counts['frames']}"
        )
    if shards_dir.is_dir():
        extra = sorted(p.name for p in shards_dir.iterdir() if p.name not in referenced)
        if extra:
            rep.notes.append(
                f"{len(extra)} file(s) in shards/ not in the manifest (left by an interrupted run; a resumed "
                f"collection replaces or adopts them): {', '.join(extra[:5])}{' ...' if len(extra) > 5 else ''}"
            )
    if not rep.complete:
        rep.notes.append(f"collection unfinished; resume it with: colman collect --out {root} (same options)")
    return rep


def _check_entry(shards_dir: Path, e: Mapping[str, Any], checksums: bool) -> str | None:
    img, meta_p = shards_dir / e["images"]["file"], shards_dir / e["meta"]["file"]
    for p, spec in ((img, e["images"]), (meta_p, e["meta"])):
        if not p.is_file():
            return f"{p.name} is missing"
        size = p.stat().st_size
        if size != spec["bytes"]:
            return f"{p.name} has {size} bytes, the manifest says {spec['bytes']} (truncated or replaced)"
        if checksums and sha256_file(p) != spec["sha256"]:
            return f"{p.name} fails its sha256 checksum (corrupted)"
    try:
        meta = json.loads(meta_p.read_bytes())
    except (OSError, ValueError) as ex:
        return f"{meta_p.name} is not readable JSON ({ex})"
    n = len(meta.get("frames", []))
    if n != e["frames"] or list(meta.get("shape", [0]))[0] != n:
        return f"{meta_p.name} describes {n} frames, the manifest says {e['frames']}"
    if meta["images"]["sha256"] != e["images"]["sha256"]:
        return f"{meta_p.name} names other images than the manifest"
    if meta["images"]["encoding"] == "raw":
        try:
            arr = np.load(img, mmap_mode="r")
        except (OSError, ValueError) as ex:
            return f"{img.name} is not a readable array ({ex})"
        if list(arr.shape) != list(meta["shape"]) or arr.dtype != np.uint8:
            return f"{img.name} holds {arr.dtype} {tuple(arr.shape)}, the metadata says uint8 {tuple(meta['shape'])}"
    else:
        offs = meta.get("png_offsets") or []
        if len(offs) != n or (offs and offs[-1][0] + offs[-1][1] != e["images"]["bytes"]):
            return f"{meta_p.name} has PNG offsets that do not cover {img.name}"
    return None


def require_valid(root: str | os.PathLike[str], *, checksums: bool = True) -> VerifyReport:
    """Verify and raise DataError naming the first problem (how ``finetune-clip`` refuses a corrupted dataset)."""
    rep = verify_dataset(root, checksums=checksums)
    if not rep.ok:
        more = f" (and {len(rep.problems) - 1} more)" if len(rep.problems) > 1 else ""
        raise DataError(
            f"dataset {root} is corrupted: {rep.problems[0]}{more}; run colman collect --verify {root} for the list, "
            "then delete the bad shards' files and their manifest entries and resume, or collect again"
        )
    return rep


# ---- reading ------------------------------------------------------------------------------------------------------
def read_shard_meta(root: str | os.PathLike[str], entry: Mapping[str, Any]) -> dict[str, Any]:
    return json.loads((Path(root) / SHARDS / entry["meta"]["file"]).read_bytes())


def load_shard_images(root: str | os.PathLike[str], meta: Mapping[str, Any]) -> np.ndarray:
    """All frames of a shard as uint8 (N, H, W, 3): memory-mapped for raw shards, decoded for PNG shards."""
    path = Path(root) / SHARDS / meta["images"]["file"]
    if meta["images"]["encoding"] == "raw":
        return np.load(path, mmap_mode="r")
    data = path.read_bytes()
    out = np.empty(tuple(meta["shape"]), dtype=np.uint8)
    for i, (off, length) in enumerate(meta["png_offsets"]):
        out[i] = np.asarray(Image.open(io.BytesIO(data[off : off + length])).convert("RGB"))
    return out
