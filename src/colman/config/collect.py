"""CLIP dataset collection settings (``colman collect``)."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option
from colman.errors import ConfigError


@dataclass(frozen=True)
class CollectConfig(ConfigBase):
    section = "collect"

    scenes: str = option(
        "living",
        "Scenes to collect from: a set (living, living-train, living-val, living-test) or comma-separated names "
        "such as FloorPlan201,FloorPlan202.",
    )
    out: str | None = option(
        None,
        "Dataset folder; an unfinished dataset there is resumed (default: RUN_DIR/dataset).",
    )
    positions_per_scene: int = option(
        100,
        "Positions the moving agent visits per scene, each giving TURNS frames (0, or more than a scene has: every "
        "reachable position but one).",
        min=0,
        max=100_000,
    )
    frame_size: int = option(
        224,
        "Width and height in pixels of the saved frames (overrides the simulator frame size).",
        min=16,
        max=1024,
        cli="size",
    )
    turns: int = option(
        12,
        "Turns of 360/TURNS degrees at each position, one frame per turn (12 x 30 degrees as in the paper; "
        "overrides the simulator turn angle).",
        choices=(4, 8, 12, 24),
    )
    shard_positions: int = option(
        16, "Positions per shard file (a shard holds up to SHARD_POSITIONS x TURNS frames).", min=1, max=10_000
    )
    image_format: str = option(
        "raw",
        "How frames are stored: raw uint8 arrays (fastest, memory-mappable) or PNG (compress level 1; ~8x smaller at 224 px on the embedded rooms).",
        choices=("raw", "png"),
    )
    split_by: str = option(
        "scene",
        "Split 60:20:20 by scene (no scene in two splits), or by image as the public COLMAN code did (near-duplicate "
        "frames of one scene leak across splits).",
        choices=("scene", "image"),
    )
    split_seed: int = option(0, "Seed of the train/val/test assignment (independent of the collection seed).", min=0)
    workers: int = option(0, "Worker processes, each collecting whole scenes (0 = one per CPU core).", min=0, max=256)
    serial: bool = option(False, "Collect in this process (same code path as a worker; for tests and debugging).")
    progress: bool = option(True, "Show a progress bar with frames/s (--no-progress: off).")

    def validate(self) -> None:
        if not self.scenes.strip():
            raise ConfigError("collect.scenes is empty; pass --scenes living or names such as FloorPlan201")
