"""The data-parallel pieces of ``colman train --distributed``, kept free of run directories and logging.

- :class:`RankLedger`: the episodes a rank plays, ``base + rank + world * j`` (j = 0, 1, ...), with the hogwild
  ledger's guarantees (:class:`~colman.rl.counters.Counters`: each index handed out once, the unfinished ones
  handed out again first after a resume);
- :class:`GradientAllReduce`: the one collective of an update: [gradients | which parameters got one | had a
  gradient, had a rollout, stop requested], summed over the ranks, so that every rank steps its Adam on the
  gradient of the concatenated batch and all ranks decide together when to stop;
- :func:`stop_flag`: SIGINT/SIGTERM set a flag, so that every rank stops at the end of the same update.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch import nn

from colman.rl.counters import Counters
from colman.rl.strategies.batched.appliers import Applier


class RankLedger:
    """The counters a rank's batched learner reports to: episodes ``base + rank + world * j``, j = 0, 1, ...

    ``state``: this rank's entry of a checkpoint (:meth:`state`), or None: a new stream after ``completed``
    episodes (a checkpoint written before the ledger was recorded per rank).
    """

    def __init__(
        self, rank: int, world: int, *, base: int = 0, completed: int = 0, updates: int = 0,
        state: dict[str, Any] | None = None, n_slots: int = 1,
    ) -> None:  # fmt: skip
        self.rank, self.world, self.base = rank, world, base
        start: dict[str, Any] = {"episodes": completed, "updates": updates}
        if state is not None:
            start["next_episode"] = self._j(int(state["next_episode"]))
            start["pending_episodes"] = [self._j(int(e)) for e in state.get("pending_episodes", [])]
        self.counters = Counters(n_slots=n_slots, start=start)

    def _j(self, e: int) -> int:
        return (e - self.base - self.rank) // self.world

    def _e(self, j: int) -> int:
        return self.base + self.rank + self.world * j

    def claim(self, total: int, slot: int = 0) -> int | None:
        mine = max(0, -(-(total - self.base - self.rank) // self.world))  # the j with base + rank + world j < total
        j = self.counters.claim(mine, slot)
        return None if j is None else self._e(j)

    def complete(self, agent_steps: int, slot: int = 0) -> int:
        return self.counters.complete(agent_steps, slot)

    def add_update(self) -> int:
        return self.counters.add_update()

    @property
    def updates(self) -> int:
        return self.counters.updates

    @property
    def completed(self) -> int:
        return self.counters.completed

    def state(self) -> dict[str, Any]:
        """Episodes completed, the next new episode and the unfinished ones below it (episode indices)."""
        s = self.counters.checkpoint_state()
        return {
            "completed": s["episodes"],
            "next_episode": self._e(s["next_episode"]),
            "pending_episodes": [self._e(j) for j in s["pending_episodes"]],
        }


@dataclass
class UpdateTotals:
    """What the ranks' one collective of an update said."""

    gradients: int  # ranks that had a gradient (0: nobody steps)
    working: int  # ranks that had a rollout (0: the run is over)
    stop: bool  # a rank was asked to stop (SIGINT / SIGTERM)
    seconds: float  # the all-reduce, waiting for the slowest rank included


class GradientAllReduce(Applier):
    """The applier of :class:`~colman.rl.strategies.batched.learner.BatchedLearner` on a rank: the ranks' gradient
    sum before the clip and the step.

    The batched loss is the sum of its segments' losses, so the sum over the ranks of their gradients is the
    gradient of the loss of the concatenated batch (all ranks' environments). A parameter that got no gradient
    on any rank keeps ``grad = None``. ``working`` (had a rollout) and ``flag["stop"]`` travel in the same buffer.
    """

    def __init__(self, params: list[nn.Parameter], device: torch.device) -> None:
        self.params, self.device = params, device
        self.numels = [p.numel() for p in params]
        self.n = sum(self.numels)
        self.ctl = self.n + len(params)
        self.buf = torch.zeros(self.ctl + 3, device=device)
        self.working = True
        self.flag: dict[str, bool] = {"stop": False}
        self.last = UpdateTotals(0, 0, False, 0.0)

    collective = True

    def reduce(self, params: list[nn.Parameter], has_gradient: bool) -> bool:
        buf, off = self.buf, 0
        buf.zero_()
        for i, (p, k) in enumerate(zip(self.params, self.numels, strict=True)):
            if p.grad is not None:
                buf[off : off + k].copy_(p.grad.reshape(-1))
                buf[self.n + i] = 1.0
            off += k
        c = self.ctl
        buf[c], buf[c + 1], buf[c + 2] = float(has_gradient), float(self.working), float(self.flag["stop"])
        t0 = time.perf_counter()
        dist.all_reduce(buf)
        tail = buf[c:].round().long().tolist()  # (waits for the collective)
        seconds = time.perf_counter() - t0
        got = buf[self.n : self.ctl].tolist()
        off = 0
        for i, (p, k) in enumerate(zip(self.params, self.numels, strict=True)):
            p.grad = buf[off : off + k].view_as(p).to(p.device, copy=True) if got[i] > 0 else None
            off += k
        self.last = UpdateTotals(gradients=tail[0], working=tail[1], stop=tail[2] > 0, seconds=seconds)
        return tail[0] > 0


@contextmanager
def stop_flag() -> Iterator[dict[str, bool]]:
    """SIGINT/SIGTERM set a flag instead of raising: the ranks stop together at the end of an update."""
    flag = {"stop": False}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: Any) -> None:
        flag["stop"] = True

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
