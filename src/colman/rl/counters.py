"""Training counters in shared memory, and the episode ledger: which episode index each worker runs next.

Workers claim an episode index before they start it (the index seeds the episode and sets the DAgger
probability), and count it completed when it ends. The ledger hands out every index 0..N-1 exactly once: an
episode whose worker died is taken back (:meth:`Counters.release`) and handed out again before any new index, so
with several workers a replacement never claims an episode still running elsewhere, and the lost one runs.

A checkpoint records ``completed`` (the episode count everything is logged against) and the ledger: the next new
index and the indices below it that are not complete (in flight, or taken back). A resume hands those out
first, so an episode that was in flight when the run stopped is run again, once, and no index is skipped or
repeated. :class:`EpisodeFailures` counts how often each episode lost its worker (a run stops at a limit).

An index also gives its episode a seed (:func:`episode_seed`), and every strategy reports an ended episode to
the loop as an :class:`EpisodeLog`.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any


def episode_seed(run_seed: int, episode: int) -> int:
    """Seed of training episode ``episode``: a function of the run seed and the index only (exact resume)."""
    return (run_seed * 1_000_003 + episode * 7919 + 12345) % (2**31 - 1)


@dataclass
class EpisodeLog:
    """What a strategy reports when an episode ends (a hogwild worker sends it to the main process)."""

    episode: int
    metrics: dict[str, float]
    agent_steps: int
    expert_steps: int
    losses: dict[str, float] = field(default_factory=dict)
    worker: int = 0


#: How many times one episode may lose its worker before the run stops (it fails the same way every time).
MAX_EPISODE_FAILURES = 3


class Counters:
    """Shared integer counters (``multiprocessing.Value``/``Array`` with one lock); also used in serial mode.

    ``start``: a checkpoint's counters (episodes, agent_steps, updates and, since the ledger exists,
    next_episode and pending_episodes; a checkpoint without them continues at index ``episodes``).
    """

    def __init__(self, ctx: Any | None = None, *, n_slots: int = 0, start: dict[str, Any] | None = None) -> None:
        ctx = ctx or mp.get_context("spawn")
        start = start or {}
        episodes = int(start.get("episodes", 0))
        pending = sorted(int(e) for e in start.get("pending_episodes", ()) or ())
        self.lock = ctx.Lock()
        self._next = ctx.Value("q", int(start.get("next_episode", episodes)), lock=False)
        self._completed = ctx.Value("q", episodes, lock=False)
        self._agent_steps = ctx.Value("q", int(start.get("agent_steps", 0)), lock=False)
        self._updates = ctx.Value("q", int(start.get("updates", 0)), lock=False)
        slots = max(n_slots, 1)
        # the episode each worker slot is running (-1: none), so a crashed worker's episode can be taken back
        self._current = ctx.Array("q", [-1] * slots, lock=False)
        # episodes taken back (or pending from a checkpoint), handed out before new ones (-1: a free cell). Room
        # for every slot's episode plus the checkpoint's: a new index is handed out only when none is waiting,
        # so waiting + running never exceeds that.
        self._returned = ctx.Array("q", pending + [-1] * slots, lock=False)

    def claim(self, total: int, slot: int = 0) -> int | None:
        """The next episode index for ``slot`` (a taken-back one first, lowest first), or None when none is left."""
        with self.lock:
            waiting = [(e, i) for i, e in enumerate(self._returned) if 0 <= e < total]
            if waiting:
                e, i = min(waiting)
                self._returned[i] = -1
            else:
                e = self._next.value
                if e >= total:
                    return None
                self._next.value = e + 1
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

    @contextlib.contextmanager
    def _held(self) -> Iterator[None]:
        """The lock, for the main process: a worker terminated inside its (tiny) critical section leaves the lock
        taken for ever, and a stopping run must still read its counters (the workers are gone by then)."""
        got = self.lock.acquire(timeout=2.0)
        try:
            yield
        finally:
            if got:
                self.lock.release()

    def release(self, slot: int) -> int | None:
        """Take back the episode a dead worker in ``slot`` was running (it is handed out again); None: it had none."""
        with self._held():
            e = self._current[slot]
            if e < 0:
                return None
            self._current[slot] = -1
            free = next(i for i, v in enumerate(self._returned) if v < 0)  # there is always room (see __init__)
            self._returned[free] = e
            return e

    @property
    def completed(self) -> int:
        return self._completed.value

    @property
    def claimed(self) -> int:
        """Episodes handed out and not taken back (running or complete)."""
        with self.lock:
            return self._next.value - sum(1 for e in self._returned if e >= 0)

    @property
    def agent_steps(self) -> int:
        return self._agent_steps.value

    @property
    def updates(self) -> int:
        return self._updates.value

    def snapshot(self) -> dict[str, int]:
        """The counters: episodes = completed (logging steps, schedules, the end of the run)."""
        with self._held():
            return {
                "episodes": self._completed.value,
                "agent_steps": self._agent_steps.value,
                "updates": self._updates.value,
            }

    def checkpoint_state(self) -> dict[str, Any]:
        """:meth:`snapshot` plus the ledger, read at one instant: what a checkpoint stores to resume exactly."""
        with self._held():
            pending = [e for e in (*self._current, *self._returned) if e >= 0]
            return {
                "episodes": self._completed.value,
                "agent_steps": self._agent_steps.value,
                "updates": self._updates.value,
                "next_episode": self._next.value,
                "pending_episodes": sorted(pending),
            }


class EpisodeFailures:
    """How many times each episode lost its worker (kept by the main process, which replaces workers)."""

    def __init__(self, limit: int = MAX_EPISODE_FAILURES) -> None:
        self.limit = limit
        self.counts: dict[int, int] = {}

    def record(self, episode: int) -> int:
        """Count one more failure of ``episode``; returns its count so far."""
        self.counts[episode] = self.counts.get(episode, 0) + 1
        return self.counts[episode]

    def exhausted(self, episode: int) -> bool:
        """Whether ``episode`` has failed ``limit`` times (running it again would fail again)."""
        return self.counts.get(episode, 0) >= self.limit
