"""Train/val/test assignment of a collected dataset: by scene (default) or by image.

Both are pure functions of names and a seed, never of collection order, so a resumed or re-run collection gets
exactly the same split.

By scene (default): whole scenes go to one split, 60:20:20 of the scenes (at least one scene in val and in test
when there are three or more). No frame of a val/test scene was seen in training.

By image (``--split-by image``): every frame is assigned on its own, as the public COLMAN code did (it shuffled
single images 60:20:20, unseeded). The 12 frames of one position and the frames of neighbouring positions look
nearly the same, so val/test frames have near-duplicates in train: the scores measure memorisation of the
training rooms, not generalisation to new rooms. Kept for comparison with that code.
"""

from __future__ import annotations

import hashlib
import random
from collections.abc import Sequence

from colman.errors import DataError

SPLITS: tuple[str, str, str] = ("train", "val", "test")
DEFAULT_RATIOS: tuple[float, float, float] = (0.6, 0.2, 0.2)


def scene_split(scenes: Sequence[str], seed: int = 0, ratios: Sequence[float] = DEFAULT_RATIOS) -> dict[str, list[str]]:
    """Assign whole scenes to train/val/test: a seeded shuffle of the sorted names, cut at the ratios.

    Val and test get round(ratio * n) scenes each, at least one when n >= 3; train gets the rest.
    """
    names = sorted(set(scenes))
    n = len(names)
    if n < 3:
        raise DataError(
            f"a split by scene needs at least 3 scenes, got {n}; collect more scenes or pass --split-by image"
        )
    order = names[:]
    random.Random(f"colman-split:{seed}").shuffle(order)
    n_val = max(1, round(ratios[1] * n))
    n_test = max(1, round(ratios[2] * n))
    n_train = n - n_val - n_test
    if n_train < 1:
        raise DataError(f"{n} scenes leave none for training at ratios {tuple(ratios)}; collect more scenes")
    return {
        "train": sorted(order[:n_train]),
        "val": sorted(order[n_train : n_train + n_val]),
        "test": sorted(order[n_train + n_val :]),
    }


def image_split(key: str, seed: int = 0, ratios: Sequence[float] = DEFAULT_RATIOS) -> str:
    """The split of one frame named ``key`` (e.g. ``FloorPlan201/3/17/5``): a stable hash cut at the ratios.

    Stable across processes and runs (sha256, not Python's salted hash); the shares approach the ratios as the
    number of frames grows.
    """
    digest = hashlib.sha256(f"colman-split:{seed}:{key}".encode()).digest()
    u = int.from_bytes(digest[:8], "big") / 2**64
    if u < ratios[0]:
        return "train"
    if u < ratios[0] + ratios[1]:
        return "val"
    return "test"
