"""The training progress bar: episodes, agent-steps/s, recent success (rich, on stderr).

Two successes, each over the last 100 episodes of its kind: ``success(100)`` of all episodes (during the DAgger
warm start the expert plays part of them), and ``policy alone`` of the episodes without an expert step (``-``
until there is one): the policy's own."""

from __future__ import annotations

import time
from typing import Any

from rich.console import Console
from rich.progress import Progress

from colman.tablefit import Words, fitting_progress

#: Seconds of logged episodes before the bar shows a rate.
MIN_RATE_WINDOW_S = 1.0


class TrainProgress:
    """A context manager around a rich Progress; ``enabled=False`` makes every call a no-op."""

    def __init__(self, total: int, done: int, *, enabled: bool = True, console: Console | None = None) -> None:
        """``console``: where the bar goes (standard error)."""
        self.enabled = enabled
        self.total, self.start_done = total, done
        self._t0 = time.perf_counter()
        self._steps0: int | None = None
        self._last = 0.0
        self.console = console or Console(stderr=True)
        self._progress: Progress | None = None
        self._task: Any = None
        if enabled:  # at 80 columns the bar and the successes give way, never the count, the rate or the ETA
            self._progress = fitting_progress(
                self.console,
                "train",
                "episodes {task.fields[sps]} agent-steps/s",
                Words("success(100) {task.fields[succ]} policy alone {task.fields[alone]}", cut=True),
            )
            self._task = self._progress.add_task("train", total=total, completed=done, sps="-", succ="-", alone="-")

    def __enter__(self) -> TrainProgress:
        if self._progress is not None:
            self._progress.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._progress is not None:
            self._progress.stop()

    def update(self, done: int, agent_steps: int, recent_success: float, alone_success: float | None = None) -> None:
        """``recent_success``: of the last 100 episodes; ``alone_success``: of the last 100 without an expert step
        (None: none yet)."""
        if self._progress is None:
            return
        now = time.perf_counter()
        if self._steps0 is None:
            self._steps0, self._t0 = agent_steps, now
        if now - self._last < 0.2 and done < self.total:
            return
        self._last = now
        window = now - self._t0  # since the first logged episode: a burst (the batched learner logs the episodes
        # of one update together) measured over microseconds would show millions of agent-steps/s
        sps = f"{(agent_steps - self._steps0) / window:.0f}" if window >= MIN_RATE_WINDOW_S else "-"
        alone = "-" if alone_success is None else f"{alone_success:.2f}"
        self._progress.update(self._task, completed=done, sps=sps, succ=f"{recent_success:.2f}", alone=alone)

    def note(self, message: str) -> None:
        """A line above the bar (worker replaced, errors)."""
        if self._progress is not None:
            self._progress.console.print(message)
        else:
            self.console.print(message)
