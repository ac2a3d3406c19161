"""Reading a collected dataset for training: a frame index with soft targets and splits, and image access.

Only the metadata files are parsed to build the index (no image is decoded); images are read shard by shard,
memory-mapped for raw shards.
"""

from __future__ import annotations

import io
import os
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from colman.classes import CLASSES
from colman.data.dataset import load_shard_images, read_manifest, read_shard_meta, require_valid
from colman.data.splits import SPLITS, image_split, scene_split
from colman.errors import DataError


def dense_target(sparse: list[list[float]], n_classes: int = len(CLASSES)) -> np.ndarray:
    """The 50-d soft target of a frame from its stored ``[[class_index, share], ...]`` pairs."""
    t = np.zeros(n_classes, dtype=np.float32)
    for idx, share in sparse:
        t[int(idx)] = share
    total = t.sum()
    return t / total if total > 0 else t  # stored shares are rounded to 6 digits: make the row sum exactly 1


@dataclass
class FrameIndex:
    """Every labelled frame of a dataset: where it is, its split and its soft target."""

    root: Path
    manifest: dict[str, Any]
    shard: np.ndarray  # (N,) int32: position in manifest["shards"]
    local: np.ndarray  # (N,) int32: frame number inside its shard
    split: np.ndarray  # (N,) int8: 0 train, 1 val, 2 test
    scene: np.ndarray  # (N,) int32: index into ``scenes``
    targets: np.ndarray  # (N, 50) float32, rows sum to 1
    scenes: list[str]
    unlabelled: int  # frames left out: no pixel of any of the 50 classes in view

    def __len__(self) -> int:
        return len(self.shard)

    def indices(self, split: str) -> np.ndarray:
        return np.flatnonzero(self.split == SPLITS.index(split))

    def counts(self) -> dict[str, int]:
        return {s: int((self.split == i).sum()) for i, s in enumerate(SPLITS)}

    def iter_shards(self, rows: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(row numbers, uint8 images) per shard for the given rows, one shard in memory at a time."""
        rows = np.asarray(rows)
        order = rows[np.argsort(self.shard[rows], kind="stable")]
        shard_of = self.shard[order]
        for s in np.unique(shard_of):
            sel = order[shard_of == s]
            entry = self.manifest["shards"][int(s)]
            meta = read_shard_meta(self.root, entry)
            images = load_shard_images(self.root, meta)
            yield sel, np.asarray(images[self.local[sel]])


def split_of_frames(manifest: dict[str, Any], scene: str, keys: list[str], split_by: str | None = None) -> list[int]:
    spec = manifest["split"]
    by = split_by or spec["by"]
    if by == "scene":
        where = {sc: SPLITS.index(s) for s in SPLITS for sc in spec.get("scenes", {}).get(s, [])}
        if scene not in where:
            raise DataError(f"scene {scene} is in no split of the manifest; the dataset is damaged")
        return [where[scene]] * len(keys)
    ratios = spec.get("ratios", (0.6, 0.2, 0.2))
    return [SPLITS.index(image_split(k, int(spec.get("seed", 0)), ratios)) for k in keys]


def open_index(
    root: str | os.PathLike[str], *, verify: bool = True, checksums: bool = True, split_by: str | None = None
) -> FrameIndex:
    """Build the frame index of a dataset, refusing a corrupted one (``verify``) with a clear error.

    split_by: override the dataset's split ("scene" needs the scene lists stored at collection; "image" works on any).
    """
    root = Path(root)
    if verify:
        require_valid(root, checksums=checksums)
    manifest = read_manifest(root)
    if split_by == "scene" and manifest["split"]["by"] != "scene":
        seed = int(manifest["split"].get("seed", 0))  # the dataset's --split-seed, as collect would have used it
        manifest["split"] = {
            **manifest["split"],
            "by": "scene",
            "scenes": scene_split(manifest["plan"]["scenes"], seed),
        }
    classes = manifest.get("classes", list(CLASSES))
    if list(classes) != list(CLASSES):
        raise DataError(f"{root} was labelled with another class list ({len(classes)} classes); collect it again")
    scenes = sorted({e["scene"] for e in manifest["shards"]})
    scene_id = {s: i for i, s in enumerate(scenes)}
    shard_l, local_l, split_l, scene_l, targets = [], [], [], [], []
    unlabelled = 0
    for si, entry in enumerate(manifest["shards"]):
        meta = read_shard_meta(root, entry)
        keep = [i for i, f in enumerate(meta["frames"]) if f["target"]]
        unlabelled += len(meta["frames"]) - len(keep)
        if not keep:
            continue
        frames = [meta["frames"][i] for i in keep]
        shard_l.append(np.full(len(keep), si, np.int32))
        local_l.append(np.asarray(keep, np.int32))
        split_l.append(
            np.asarray(split_of_frames(manifest, entry["scene"], [f["key"] for f in frames], split_by), np.int8)
        )
        scene_l.append(np.full(len(keep), scene_id[entry["scene"]], np.int32))
        targets.append(np.stack([dense_target(f["target"]) for f in frames]))
    if not shard_l:
        raise DataError(f"{root} holds no labelled frames; collect some with colman collect --out {root}")
    return FrameIndex(
        root=root,
        manifest=manifest,
        shard=np.concatenate(shard_l),
        local=np.concatenate(local_l),
        split=np.concatenate(split_l),
        scene=np.concatenate(scene_l),
        targets=np.concatenate(targets),
        scenes=scenes,
        unlabelled=unlabelled,
    )


class ImageStore:
    """Random access to the frames of a :class:`FrameIndex` by row number (for training batches).

    Raw shards are memory-mapped once and sliced; PNG shards are decoded frame by frame from their offsets, so a
    random batch never decodes a whole shard.
    """

    MAX_OPEN = 128  # memory maps hold a file descriptor each; 400k frames are ~2,000 shards

    def __init__(self, index: FrameIndex) -> None:
        self.index = index
        self._arrays: OrderedDict[int, np.ndarray] = OrderedDict()
        self._png: dict[int, tuple[Path, list[list[int]]]] = {}

    def _shard(self, s: int) -> None:
        entry = self.index.manifest["shards"][s]
        meta = read_shard_meta(self.index.root, entry)
        if meta["images"]["encoding"] == "raw":
            self._arrays[s] = load_shard_images(self.index.root, meta)
            while len(self._arrays) > self.MAX_OPEN:
                self._arrays.popitem(last=False)
        else:
            self._png[s] = (self.index.root / "shards" / meta["images"]["file"], meta["png_offsets"])

    def get(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows)
        h, w = self.index.manifest["image"]["height"], self.index.manifest["image"]["width"]
        out = np.empty((len(rows), h, w, 3), dtype=np.uint8)
        for j, r in enumerate(rows):
            s, i = int(self.index.shard[r]), int(self.index.local[r])
            if s not in self._arrays and s not in self._png:
                self._shard(s)
            if s in self._arrays:
                self._arrays.move_to_end(s)
                out[j] = self._arrays[s][i]
            else:
                out[j] = _decode_png_at(*self._png[s], i)
        return out


def _decode_png_at(path: Path, offsets: list[list[int]], i: int) -> np.ndarray:
    off, length = offsets[i]
    with open(path, "rb") as fh:
        fh.seek(off)
        data = fh.read(length)
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
