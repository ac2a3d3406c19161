"""Recording settings for ``colman eval --record N`` / ``--record-failures`` (see docs/recordings.md)."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option

#: Failed episodes recorded by ``--record-failures`` when ``--record N`` is not given.
DEFAULT_FAILURES = 10


@dataclass(frozen=True)
class RecordConfig(ConfigBase):
    """What ``colman eval`` records (``[record]`` in a config file)."""

    section = "record"

    episodes: int = option(
        0,
        "Save the first N episodes as animations (both views, top-down map, captions) in <run>/recordings; "
        "with --record-failures, the first N failed episodes.",
        min=0,
        max=100_000,
        cli="record",
    )
    failures: bool = option(
        False, "Record failed episodes only (the first --record N of them, 10 if --record is not given).",
        cli="record_failures",
    )  # fmt: skip
    format: str = option(
        "gif",
        "Recording format: GIF (Pillow), or MP4 when an encoder is importable (imageio-ffmpeg, else OpenCV); "
        "without one, GIF with a note.",
        choices=("gif", "mp4"),
        cli="record_format",
    )
    size: int = option(168, "Height in pixels of each panel of a recording (views are scaled to it).",
                       min=64, max=1024, cli="record_size")  # fmt: skip
    fps: float = option(4.0, "Joint steps per second of a recording.", min=0.5, max=60.0, cli="record_fps")

    @property
    def enabled(self) -> bool:
        return self.episodes > 0 or self.failures

    @property
    def limit(self) -> int:
        return self.episodes if self.episodes > 0 else DEFAULT_FAILURES
