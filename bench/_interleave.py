"""The batched learner against its model's ceiling in the same seconds (bench/train.py).

bench/train.py times the ceiling (the model's forward+backward alone) for a few rollouts, then the trained run for
minutes. On a shared machine the speed of the model itself drifts over minutes (the same ceiling rollout can take
anywhere from 3.8 to 6.1 s within one run on a 2-core host), so a ratio of two figures taken minutes apart carries
that drift. Here the trained run is timed with one ceiling rollout run after each of its rollouts: each training rollout and the
ceiling rollout beside it see the same machine, and the ratio of their sums is the share of the training time
the model would need alone.

- training time of a rollout: from the end of the previous ceiling rollout to the end of this rollout, so the
  loop's own work between rollouts (episode accounting, metrics) is in it; its agent-steps are the environment
  steps it took (x 2 agents);
- rollouts are counted from the one after the ``skip``-th ended episode (as ``window_rate``), so the start-up and the
  first filling of the view cache are left out alike;
- the ceiling rollout is the bench's own (``batched_ceiling_rollout``: its own model, 50 joint steps at the same
  batch, the same threads and precision).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from colman.rl.strategies.batched.learner import BatchedLearner


@dataclass
class Interleaved:
    """What :func:`interleaved` recorded: per counted rollout, agent-steps, training seconds, ceiling seconds."""

    ceiling_steps: int  # agent-steps of one ceiling rollout
    skip: int  # ended episodes left out before counting
    rows: list[tuple[int, float, float]] = field(default_factory=list)

    def trained(self) -> float:
        return sum(r[0] for r in self.rows) / max(sum(r[1] for r in self.rows), 1e-9)

    def ceiling(self) -> float:
        return self.ceiling_steps * len(self.rows) / max(sum(r[2] for r in self.rows), 1e-9)


@contextmanager
def interleaved(ceiling_rollout: Callable[[], None], ceiling_steps: int, skip: int) -> Iterator[Interleaved]:
    """Within the block, every :class:`BatchedLearner` rollout is followed by one ``ceiling_rollout()``."""
    rec = Interleaved(ceiling_steps, skip)
    plain = BatchedLearner.rollout
    last_end: list[float | None] = [None]
    ended = [0]

    def rollout(self: BatchedLearner, count: bool = True) -> tuple[bool, list[Any]]:
        steps = [0]
        bank_step = self.bank.step

        def counted(todo: dict[int, list[int]], want: dict[int, bool]) -> Any:
            steps[0] += len(todo) * self.n_agents
            return bank_step(todo, want)

        self.bank.step = counted  # type: ignore[method-assign]
        start = time.perf_counter() if last_end[0] is None else last_end[0]
        try:
            out = plain(self, count)
        finally:
            self.bank.step = bank_step  # type: ignore[method-assign]
        end = time.perf_counter()
        counted_from = ended[0] >= rec.skip
        ended[0] += len(out[1])
        if steps[0] == 0:
            last_end[0] = None
            return out
        ceiling_rollout()
        last_end[0] = time.perf_counter()
        if counted_from:
            rec.rows.append((steps[0], end - start, last_end[0] - end))
        return out

    BatchedLearner.rollout = rollout  # type: ignore[method-assign]
    try:
        yield rec
    finally:
        BatchedLearner.rollout = plain  # type: ignore[method-assign]
