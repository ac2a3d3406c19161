"""The contract between the training loop (:class:`colman.rl.loop.Trainer`) and an update strategy.

A strategy (:mod:`colman.rl.strategies`) decides where the model lives and how it is stepped, which process plays
which episode, and plays the run. It is built with the run's settings, its problem and a :class:`Reporter`, and
talks to the loop only through that reporter: each episode it counts complete, each validation round, the
validation requests, the notes and the rows it logs. Everything else (resume, checkpoints, logs, progress, the
result) is the loop's; the loop reads the strategy through :class:`Strategy`.

:class:`StrategyBase` holds the defaults every strategy shares.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import torch
from torch import nn

from colman.config.settings import TrainSettings
from colman.rl.counters import Counters, EpisodeLog
from colman.rl.problems import Problem

#: What a resume gives a strategy: (the counters to start from, the checkpoint read, or None for a new run).
Restore = Callable[[], tuple[dict[str, Any], dict[str, Any] | None]]


class Reporter(Protocol):
    """What the loop offers a strategy while it plays the run."""

    @property
    def done(self) -> int:
        """Training episodes counted complete so far."""
        ...

    def note(self, message: str) -> None:
        """A line on standard error (start-up notes)."""
        ...

    def alert(self, message: str) -> None:
        """A line above the progress bar (a worker replaced, a worker's error)."""
        ...

    def log(self, metrics: dict[str, float], **fields: Any) -> None:
        """A row of the run's log at the current episode count (nothing where this process has no run)."""
        ...

    def episode(self, log: EpisodeLog) -> None:
        """A training episode finished and is counted complete."""
        ...

    def val(self, report: dict[str, Any]) -> None:
        """A validation round scored elsewhere (``{"episode", "metrics", "n"}``)."""
        ...

    def validate(self, at: int | None = None) -> None:
        """A validation request: score the model in this process now if a round is due (or as the round ``at``)."""
        ...

    def replaced(self, message: str) -> None:
        """A worker process died and was replaced (``message`` says which and why)."""
        ...

    def stopping(self) -> None:
        """The run stops: the episodes reported from now on go into the final checkpoint, not a periodic one."""
        ...


class Strategy(Protocol):
    """What the loop calls on a strategy, in this order: setup, start, make_counters, run, finish."""

    name: str
    #: processes or environments that play episodes at once (perf/workers)
    workers: int
    #: write a checkpoint when an unexpected error stops the run (distributed: another rank died)
    checkpoint_on_error: bool

    def setup(self, model: nn.Module) -> tuple[nn.Module, torch.optim.Optimizer]:
        """The model where it trains, and its optimiser (before a resume loads their states)."""
        ...

    def start(self, restore: Restore) -> dict[str, Any]:
        """The counters the run starts from; ``restore()`` loads the run's checkpoint into this process."""
        ...

    def make_counters(self, start: dict[str, Any]) -> Counters: ...

    def run(self) -> None: ...

    def checkpoint_state(self) -> tuple[dict[str, Any], dict[str, Any] | None]:
        """(the checkpoint's counters and ledger, extra top-level entries)."""
        ...

    def perf(self) -> dict[str, float]:
        """perf/* values of this strategy added to each train/* row."""
        ...

    def finish(self, checkpoint: Any, *, interrupted: bool) -> None:
        """After the final checkpoint (the end, or a stop by a signal)."""
        ...


def unused_options(cfg: Any, names: Sequence[str], used_by: str, instead: str) -> str | None:
    """The line that names the options of ``names`` set away from their defaults in ``cfg`` (a config dataclass),
    which the run's strategy does not read; None when all are at their defaults."""
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    set_ = [f"--{n.replace('_', '-')} {getattr(cfg, n)}" for n in names if getattr(cfg, n) != defaults[n]]
    if not set_:
        return None
    what = "an option" if len(set_) == 1 else "options"
    return f"{', '.join(set_)}: {what} of {used_by}, which this run does not use ({instead})"


class StrategyBase:
    """The defaults; a strategy overrides :meth:`setup`, :meth:`make_counters` and :meth:`run` at least.

    It keeps what it was given and what it made: ``settings``, ``cfg`` (the ``train`` section), ``problem``,
    ``report``, and after the loop's calls ``model``, ``optimizer`` (:meth:`setup`) and ``counters``
    (:meth:`make_counters`)."""

    name = ""
    checkpoint_on_error = False
    #: ``train`` options this strategy does not read, whose owner, and what it reads instead: a value set away from
    #: its default is named in a note at the start (a config file shared by both trainers stays valid).
    unused: tuple[tuple[str, ...], str, str] = ((), "", "")

    def __init__(self, settings: TrainSettings, problem: Problem, report: Reporter) -> None:
        self.settings, self.cfg, self.problem, self.report = settings, settings.train, problem, report
        self.workers = 1
        self.model: Any = None
        self.optimizer: Any = None
        self.counters: Any = None
        names, used_by, instead = self.unused
        if names and (line := unused_options(self.cfg, names, used_by, instead)) is not None:
            report.note(line)

    @staticmethod
    def check_capacity(settings: TrainSettings, model: nn.Module) -> None:
        """Refuse, before the run directory is made, a run this machine cannot hold (ConfigError); by default
        anything goes."""

    def setup(self, model: nn.Module) -> tuple[nn.Module, torch.optim.Optimizer]:
        raise NotImplementedError

    def start(self, restore: Restore) -> dict[str, Any]:
        return restore()[0]

    def make_counters(self, start: dict[str, Any]) -> Counters:
        raise NotImplementedError

    def run(self) -> None:
        raise NotImplementedError

    def checkpoint_state(self) -> tuple[dict[str, Any], dict[str, Any] | None]:
        return self.counters.checkpoint_state(), None

    def perf(self) -> dict[str, float]:
        return {}

    def finish(self, checkpoint: Any, *, interrupted: bool) -> None:
        pass
