"""The data-parallel pieces of ``colman train --distributed``, kept free of run directories and logging.

- :class:`RankCounters`: which episodes a rank plays (base + rank + world * j) for the trainer's Worker;
- :class:`GradientSync`: the one flat buffer a round all-reduces: the gradient sums of the round's rollouts, how many
  rollouts gave each parameter a gradient, and the round's control numbers (rollouts, work left, stop requested,
  episodes and agent-steps per rank), so that a round costs exactly one collective;
- :func:`stop_flag`: SIGINT/SIGTERM set a flag, so that every rank stops at the end of the same round.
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


class RankCounters:
    """The counters a :class:`Worker` reports to, for one rank: episodes ``base + rank + world * j``, j = 0, 1, ..."""

    def __init__(self, rank: int, world: int, *, base: int = 0, completed: int = 0) -> None:
        self.rank, self.world, self.base = rank, world, base
        self.next = completed  # on resume the rank continues after the episodes it completed
        self.completed = completed

    def claim(self, total: int, slot: int = 0) -> int | None:
        e = self.base + self.rank + self.world * self.next
        if e >= total:
            return None
        self.next += 1
        return e

    def complete(self, agent_steps: int, slot: int = 0) -> int:
        self.completed += 1
        return self.completed

    def add_update(self) -> int:
        return 0  # updates are counted per round, by the trainer


class GradientReady:
    """Stands in for the optimiser inside ``Worker.rollout``: ``step()`` only records that a gradient is ready."""

    def __init__(self) -> None:
        self.ready = False

    def step(self, closure: Any = None) -> None:
        self.ready = True


@dataclass
class RoundTotals:
    rollouts: int
    working: bool
    stop: bool
    episodes: list[int]
    agent_steps: list[int]
    seconds: float


class GradientSync:
    """The round's flat buffer: gradient sums, a has-gradient count per parameter and the control numbers."""

    def __init__(self, params: list[nn.Parameter], world: int, device: torch.device) -> None:
        self.params, self.world, self.device = params, world, device
        self.numels = [p.numel() for p in params]
        self.n = sum(self.numels)
        self.ctl = self.n + len(params)  # [rollouts, working, stop, episodes x world, agent-steps x world]
        self.buf = torch.zeros(self.ctl + 3 + 2 * world)

    def reset(self) -> None:
        self.buf.zero_()

    def add_gradients(self) -> None:
        """Add the gradient now on the parameters (one rollout's; a worker pushed it there) to the sums."""
        off = 0
        for i, (p, k) in enumerate(zip(self.params, self.numels, strict=True)):
            if p.grad is not None:
                self.buf[off : off + k].add_(p.grad.reshape(-1))
                self.buf[self.n + i] += 1.0
            off += k
        self.buf[self.ctl] += 1.0

    def reduce(self, *, rank: int, working: bool, stop: bool, episodes: int, agent_steps: int) -> RoundTotals:
        """The one collective of a round (episode and step counts per round are small: exact in float32)."""
        c, w = self.ctl, self.world
        self.buf[c + 1], self.buf[c + 2] = float(working), float(stop)
        self.buf[c + 3 + rank], self.buf[c + 3 + w + rank] = float(episodes), float(agent_steps)
        t0 = time.perf_counter()
        if self.device.type == "cpu":
            dist.all_reduce(self.buf)
        else:  # NCCL: the buffer visits the GPU for the collective only
            on_device = self.buf.to(self.device)
            dist.all_reduce(on_device)
            self.buf.copy_(on_device.cpu())
        tail = self.buf[c:].round().long().tolist()
        return RoundTotals(
            rollouts=tail[0], working=tail[1] > 0, stop=tail[2] > 0, episodes=tail[3 : 3 + w],
            agent_steps=tail[3 + w : 3 + 2 * w], seconds=time.perf_counter() - t0,
        )  # fmt: skip

    def apply_mean(self, rollouts: int) -> None:
        """Set each parameter's gradient to the mean over the round's rollouts (None where no rollout had one)."""
        self.buf[: self.n].div_(rollouts)
        off = 0
        for i, (p, k) in enumerate(zip(self.params, self.numels, strict=True)):
            p.grad = self.buf[off : off + k].view_as(p) if self.buf[self.n + i] > 0 else None
            off += k


@contextmanager
def stop_flag() -> Iterator[dict[str, bool]]:
    """SIGINT/SIGTERM set a flag instead of raising: the ranks stop together at the end of a round."""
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
