"""The update strategies of the training loop (:class:`colman.rl.loop.Trainer`): how the model is stepped.

A strategy decides where the model lives and how it is updated (:meth:`Strategy.setup`), which process plays
which episode (:meth:`Strategy.make_counters`: the ledger), and plays the run (:meth:`Strategy.run`), reporting
each episode it counts complete to ``loop.on_episode`` and each validation round to ``loop.on_val``. Everything
else (resume, checkpoints, logs, progress, the result) is the loop's.

Each strategy is a folder whose ``strategy.py`` is the plug-in and whose other files are its parts:

- :mod:`~colman.rl.strategies.hogwild` (``--trainer hogwild``, the default: the paper's A3C);
- :mod:`~colman.rl.strategies.batched` (``--trainer batched``: N environments in lockstep, one update per rollout);
- :mod:`~colman.rl.strategies.distributed` (``--distributed``: the batched learner on every torch.distributed
  rank, gradients summed over the ranks before the one optimiser step).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

if TYPE_CHECKING:
    from colman.rl.counters import Counters
    from colman.rl.loop import Trainer


def unused_options(cfg: Any, names: Sequence[str], used_by: str, instead: str) -> str | None:
    """The line that names the options of ``names`` set away from their defaults in ``cfg`` (a config dataclass),
    which the run's strategy does not read; None when all are at their defaults."""
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    set_ = [f"--{n.replace('_', '-')} {getattr(cfg, n)}" for n in names if getattr(cfg, n) != defaults[n]]
    if not set_:
        return None
    what = "an option" if len(set_) == 1 else "options"
    return f"{', '.join(set_)}: {what} of {used_by}, which this run does not use ({instead})"


class Strategy:
    """The defaults; a strategy overrides :meth:`setup`, :meth:`make_counters` and :meth:`run` at least."""

    name = ""
    #: Write a checkpoint when an unexpected error stops the run (distributed: another rank died).
    checkpoint_on_error = False
    #: ``train`` options this strategy does not read, whose owner, and what it reads instead: a value set away from
    #: its default is named in a note at the start (a config file shared by both trainers stays valid).
    unused: tuple[tuple[str, ...], str, str] = ((), "", "")

    def __init__(self, loop: Trainer) -> None:
        self.loop, self.cfg = loop, loop.cfg
        self.workers = 1  # perf/workers: processes or environments that play episodes at once
        names, used_by, instead = self.unused
        if names and (line := unused_options(self.cfg, names, used_by, instead)) is not None:
            loop.note(line)

    def setup(self, model: nn.Module) -> tuple[nn.Module, torch.optim.Optimizer]:
        """The model where it trains, and its optimiser (before a resume loads their states)."""
        raise NotImplementedError

    def start(self, resume: Callable[[], tuple[dict[str, Any], dict[str, Any] | None]]) -> dict[str, Any]:
        """The counters the run starts from; ``resume()`` loads the run's checkpoint into this process (the loop's
        :meth:`~colman.rl.loop.Trainer._resume`) and returns (its counters, the checkpoint or None)."""
        return resume()[0]

    def make_counters(self, start: dict[str, Any]) -> Counters:
        raise NotImplementedError

    def run(self) -> None:
        raise NotImplementedError

    def checkpoint_state(self) -> tuple[dict[str, Any], dict[str, Any] | None]:
        """(the checkpoint's counters and ledger, extra top-level entries)."""
        return self.loop.counters.checkpoint_state(), None

    def perf(self) -> dict[str, float]:
        """perf/* values of this strategy added to each train/* row."""
        return {}

    def finish(self, checkpoint: Any, *, interrupted: bool) -> None:
        """After the final checkpoint (the end, or a stop by a signal)."""


def make_strategy(loop: Trainer, *, group: Any = None, on_update: Any = None, record: bool = False) -> Strategy:
    """The strategy of the run's ``train`` config: distributed when ``--distributed``, else ``--trainer``."""
    cfg = loop.cfg
    if getattr(cfg, "distributed", False):
        from colman.rl.strategies.distributed.strategy import (
            Distributed,  # import cycle: each strategy imports this module
        )

        return Distributed(loop, group=group, on_update=on_update, record=record)
    if getattr(cfg, "trainer", "hogwild") == "batched":
        from colman.rl.strategies.batched.strategy import Batched  # import cycle: as above

        return Batched(loop)
    from colman.rl.strategies.hogwild.strategy import Hogwild  # import cycle: as above

    return Hogwild(loop)
