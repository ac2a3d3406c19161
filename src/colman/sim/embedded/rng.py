"""A random stream that stays the same across Python and NumPy versions.

Scenes must be identical everywhere, always. NumPy's ``Generator`` does not promise stream compatibility
across releases, and of Python's ``random`` only ``Random(int).random()`` is promised to stay the same, so
every draw here is built from ``random()`` alone, and seeds come from SHA-256 of a string (not ``hash()``,
which is salted per process).
"""

from __future__ import annotations

import hashlib
import math
import random
from collections.abc import Sequence
from typing import TypeVar

T = TypeVar("T")


def seed_from(key: str) -> int:
    """A 64-bit seed from a string, the same in every process."""
    return int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "big")


class StableRandom:
    """Uniform, integer, choice and shuffle draws built only on ``random.Random(seed).random()``."""

    def __init__(self, seed: int | str) -> None:
        self._r = random.Random(seed_from(seed) if isinstance(seed, str) else int(seed))

    def random(self) -> float:
        return self._r.random()

    def uniform(self, a: float, b: float) -> float:
        return a + (b - a) * self._r.random()

    def randint(self, a: int, b: int) -> int:
        """An integer in [a, b], both included."""
        return min(b, a + int(self._r.random() * (b - a + 1)))

    def chance(self, p: float) -> bool:
        return self._r.random() < p

    def choice(self, seq: Sequence[T]) -> T:
        if not seq:
            raise IndexError("choice from an empty sequence")
        return seq[self.randint(0, len(seq) - 1)]

    def weighted(self, items: Sequence[T], weights: Sequence[float]) -> T:
        total = float(sum(weights))
        x = self._r.random() * total
        for item, w in zip(items, weights, strict=True):
            x -= w
            if x < 0:
                return item
        return items[-1]

    def shuffled(self, seq: Sequence[T]) -> list[T]:
        out = list(seq)
        for i in range(len(out) - 1, 0, -1):
            j = self.randint(0, i)
            out[i], out[j] = out[j], out[i]
        return out

    def snapped(self, a: float, b: float, step: float) -> float:
        """A multiple of ``step`` in [a, b]."""
        lo, hi = math.ceil(a / step - 1e-9), math.floor(b / step + 1e-9)
        return round(self.randint(lo, hi) * step, 6)
