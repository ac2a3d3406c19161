"""What the renderer works on and gives: the boxes it draws, the colours of their ids, and a drawn view.

:class:`Parts` and :class:`Palette` go in to :class:`~colman.sim.embedded.rendering.render.Renderer`; a
:class:`View` (ids, depth, RGB and pixel counts) comes out, and is what the view cache keeps and events read.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Parts:
    """Boxes to draw: lo/hi corners (P, 3) float32 and the id (P,) each one paints."""

    lo: np.ndarray
    hi: np.ndarray
    ids: np.ndarray

    @staticmethod
    def empty() -> Parts:
        return Parts(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), np.zeros(0, np.int16))

    @staticmethod
    def concat(items: list[Parts]) -> Parts:
        items = [p for p in items if len(p.ids)]
        if not items:
            return Parts.empty()
        return Parts(np.concatenate([p.lo for p in items]), np.concatenate([p.hi for p in items]),
                     np.concatenate([p.ids for p in items]))  # fmt: skip

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Palette:
    """Per-id base colours (N, 3) float32 and pattern codes (N,)."""

    base: np.ndarray
    pattern: np.ndarray

    @functools.cached_property
    def columns(self) -> np.ndarray:
        """The base colours by channel, (3, N) contiguous (what ``shading.shade`` gathers from)."""
        return np.ascontiguousarray(self.base.T)


@dataclass
class View:
    """One rendered view: ids (H, W) int16, depth (H, W) float32 metres, rgb (H, W, 3) uint8 (or None)."""

    ids: np.ndarray
    depth: np.ndarray
    rgb: np.ndarray | None
    counts: np.ndarray  # pixels per id
    memo: dict = field(default_factory=dict)  # things derived from this view (object counts, metadata lists)

    @property
    def nbytes(self) -> int:
        return (
            self.ids.nbytes + self.depth.nbytes + (self.rgb.nbytes if self.rgb is not None else 0) + self.counts.nbytes
        )
