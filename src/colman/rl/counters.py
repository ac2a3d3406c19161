"""Training counters in shared memory: episodes claimed / completed, agent-steps, optimiser updates.

Workers claim an episode index before they start it (the index seeds the episode and sets the DAgger
probability), and count it completed when it ends. A checkpoint records ``completed``; on resume both counters
start from it, so an episode that was in flight when the run stopped is simply run again.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Any


class Counters:
    """Shared integer counters (``multiprocessing.Value`` with one lock); also used in serial mode."""

    def __init__(self, ctx: Any | None = None, *, n_slots: int = 0, start: dict[str, int] | None = None) -> None:
        ctx = ctx or mp.get_context("spawn")
        start = start or {}
        self.lock = ctx.Lock()
        self._claimed = ctx.Value("q", start.get("episodes", 0), lock=False)
        self._completed = ctx.Value("q", start.get("episodes", 0), lock=False)
        self._agent_steps = ctx.Value("q", start.get("agent_steps", 0), lock=False)
        self._updates = ctx.Value("q", start.get("updates", 0), lock=False)
        # the episode each worker slot is running (-1: none), so a crashed worker's episode can be handed back
        self._current = ctx.Array("q", [-1] * max(n_slots, 1), lock=False)

    def claim(self, total: int, slot: int = 0) -> int | None:
        """The next episode index, or None when ``total`` episodes are claimed already."""
        with self.lock:
            e = self._claimed.value
            if e >= total:
                return None
            self._claimed.value = e + 1
            self._current[slot] = e
            return e

    def complete(self, agent_steps: int, slot: int = 0) -> int:
        """Count one finished episode; returns the number completed so far."""
        with self.lock:
            self._completed.value += 1
            self._agent_steps.value += agent_steps
            self._current[slot] = -1
            return self._completed.value

    def add_update(self) -> int:
        with self.lock:
            self._updates.value += 1
            return self._updates.value

    def release(self, slot: int) -> int | None:
        """Hand back the episode a dead worker was running (so the run still reaches its total)."""
        with self.lock:
            e = self._current[slot]
            if e < 0:
                return None
            self._current[slot] = -1
            self._claimed.value -= 1
            return e

    @property
    def completed(self) -> int:
        return self._completed.value

    @property
    def claimed(self) -> int:
        return self._claimed.value

    @property
    def agent_steps(self) -> int:
        return self._agent_steps.value

    @property
    def updates(self) -> int:
        return self._updates.value

    def snapshot(self) -> dict[str, int]:
        """Counters for a checkpoint: episodes = completed (in-flight episodes are redone after a resume)."""
        with self.lock:
            return {
                "episodes": self._completed.value,
                "agent_steps": self._agent_steps.value,
                "updates": self._updates.value,
            }
