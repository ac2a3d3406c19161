"""Embeddings of a frozen encoder, cached by frame digest.

A frozen CLIP encoder costs tens of milliseconds per frame on a CPU, and an agent sees the same frame many times
(turning back and forth, waiting with Pass, blocked moves, the other agent at the same pose, evaluation replays). The
encoder's output depends only on the frame's bytes, so it is cached under a digest of those bytes: a repeated frame
is never re-encoded. One cache serves both agents (their frames go through one call, and identical frames in one
batch are encoded once).

The cache is an LRU bounded by entry count (``max_entries``; 0 disables it). Memory is about
``max_entries * dim * 4`` bytes (65,536 x 512 floats = 128 MiB). Each process (A3C worker) has its own cache.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable

import torch


def frame_digest(frame: torch.Tensor) -> bytes:
    """16-byte blake2b of a uint8 frame's bytes and shape (shape included so a reshaped frame never collides)."""
    arr = frame.detach().cpu().contiguous().numpy()
    h = hashlib.blake2b(arr.tobytes(), digest_size=16)
    h.update(repr(tuple(arr.shape)).encode())
    return h.digest()


class EmbeddingCache:
    """LRU of frame digest -> embedding (a 1-d tensor), with hit statistics."""

    def __init__(self, max_entries: int = 65536) -> None:
        if max_entries < 0:
            raise ValueError("max_entries must be >= 0")
        self.max_entries = max_entries
        self._store: OrderedDict[bytes, torch.Tensor] = OrderedDict()
        self.hits = 0
        self.misses = 0

    @property
    def enabled(self) -> bool:
        return self.max_entries > 0

    def __len__(self) -> int:
        return len(self._store)

    @property
    def hit_rate(self) -> float:
        total = self.hits + self.misses
        return self.hits / total if total else 0.0

    def stats(self) -> dict[str, float | int]:
        """hits, misses, hit_rate, entries, max_entries, bytes (for logging under perf/)."""
        nbytes = sum(t.numel() * t.element_size() for t in self._store.values())
        return {
            "hits": self.hits,
            "misses": self.misses,
            "hit_rate": self.hit_rate,
            "entries": len(self._store),
            "max_entries": self.max_entries,
            "bytes": nbytes,
        }

    def clear(self) -> None:
        """Drop every entry (statistics are kept)."""
        self._store.clear()

    def reset_stats(self) -> None:
        self.hits = 0
        self.misses = 0

    def lookup(self, frames: torch.Tensor, encode: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """Embeddings ``[N, D]`` of uint8 ``frames [N, ...]``; only frames not yet cached go through ``encode``.

        ``encode`` takes a batch of frames ``[K, ...]`` and returns ``[K, D]``. Duplicates within ``frames`` are
        encoded once. A disabled cache (max_entries 0) calls ``encode`` on everything and counts every frame as a miss.
        """
        n = frames.shape[0]
        if not self.enabled:
            self.misses += n
            return encode(frames)
        keys = [frame_digest(frames[i]) for i in range(n)]
        found: dict[bytes, torch.Tensor] = {}
        todo: list[int] = []
        todo_keys: dict[bytes, int] = {}
        for i, k in enumerate(keys):
            if k in found or k in todo_keys:
                self.hits += 1
                continue
            hit = self._store.get(k)
            if hit is not None:
                self._store.move_to_end(k)
                found[k] = hit
                self.hits += 1
            else:
                todo_keys[k] = len(todo)
                todo.append(i)
                self.misses += 1
        if todo:
            fresh = encode(frames[todo]).detach()
            for k, row in todo_keys.items():
                emb = fresh[row].clone()  # own storage: the batch tensor is not kept alive by the cache
                found[k] = emb
                self._store[k] = emb
            while len(self._store) > self.max_entries:
                self._store.popitem(last=False)
        return torch.stack([found[k] for k in keys])
