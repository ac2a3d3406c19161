"""A small synthetic dataset in the collected format, for tests, benchmarks and smoke runs without a simulator.

Each frame is made of horizontal bands, one per class in view, painted in that class's fixed colour with a little
noise; the soft target is each band's share of the pixels, exactly as collection computes it from instance
masks. It is learnable (colour -> class) yet not trivial for a randomly initialised CLIP. It goes through the
same writer, manifest and verification as a real collection.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from colman.classes import CLASSES
from colman.config.collect import CollectConfig
from colman.data import dataset as ds
from colman.data.resume import make_split, open_dataset


def write_synthetic_dataset(
    out: str | os.PathLike[str],
    *,
    scenes: int = 5,
    frames_per_scene: int = 48,
    frames_per_shard: int = 24,
    size: int = 32,
    classes_per_frame: int = 3,
    n_classes: int = 12,
    image_format: str = "raw",
    split_by: str = "scene",
    seed: int = 0,
) -> Path:
    """Write a complete dataset of ``scenes`` x ``frames_per_scene`` frames to ``out`` and return its path.

    n_classes: how many of the 50 classes appear at all (the first n); a smaller number makes it easier to learn.
    """
    out = Path(out)
    rng = np.random.default_rng(seed)
    names = [f"FloorPlan{201 + i}" for i in range(scenes)]
    cfg = CollectConfig(scenes=",".join(names), split_by=split_by)
    plan = {"scenes": names, "seed": seed, "synthetic": True, "size": size, "image_format": image_format}
    manifest = open_dataset(out, plan, make_split(cfg, names))
    manifest["image"] = {"height": size, "width": size, "channels": 3, "dtype": "uint8", "encoding": image_format}
    palette = np.random.default_rng(12345).integers(0, 256, (len(CLASSES), 3))
    for scene in names:
        n_shards = -(-frames_per_scene // frames_per_shard)
        for k in range(n_shards):
            count = min(frames_per_shard, frames_per_scene - k * frames_per_shard)
            frames = np.empty((count, size, size, 3), np.uint8)
            metas = []
            for i in range(count):
                frame_no = k * frames_per_shard + i
                chosen = rng.choice(n_classes, classes_per_frame, replace=False)
                cuts = np.sort(rng.choice(np.arange(1, size), classes_per_frame - 1, replace=False))
                edges = np.r_[0, cuts, size]
                pixels: dict[int, int] = {}
                for c, a, b in zip(chosen, edges[:-1], edges[1:], strict=True):
                    frames[i, a:b] = palette[c]
                    pixels[int(c)] = int((b - a) * size)
                noise = rng.integers(-12, 13, frames[i].shape)
                frames[i] = np.clip(frames[i].astype(int) + noise, 0, 255).astype(np.uint8)
                total = sum(pixels.values())
                metas.append(
                    {
                        "key": f"{scene}/p{frame_no:05d}/t00",
                        "position": frame_no,
                        "turn": 0,
                        "target": [[c, round(p / total, 6)] for c, p in sorted(pixels.items())],
                    }
                )
            manifest["shards"].append(
                ds.write_shard(out, scene, k, frames, metas, encoding=image_format, extra={"synthetic": True})
            )
        manifest["scenes"][scene] = {"shards": n_shards}
    manifest["complete"] = True
    ds.write_manifest(out, manifest)
    return out
