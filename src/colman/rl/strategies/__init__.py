"""The update strategies of the training loop (:class:`colman.rl.loop.Trainer`): how the model is stepped.

A strategy is the loop's plug-in under the contract of :mod:`colman.rl.strategy`: it decides where the model
lives and how it is updated, which process plays which episode (the ledger), and plays the run, reporting each
episode it counts complete and each validation round through the loop's reporter. Each strategy is a folder
whose ``strategy.py`` is the plug-in and whose other files are its parts:

- :mod:`~colman.rl.strategies.hogwild` (``--trainer hogwild``, the default: the paper's A3C);
- :mod:`~colman.rl.strategies.batched` (``--trainer batched``: N environments in lockstep, one update per rollout);
- :mod:`~colman.rl.strategies.distributed` (``--distributed``: the batched learner on every torch.distributed
  rank, gradients summed over the ranks before the one optimiser step).
"""

from __future__ import annotations

from typing import Any

from colman.config.settings import TrainSettings
from colman.rl.problems import Problem
from colman.rl.strategies.batched.strategy import Batched
from colman.rl.strategies.distributed.strategy import Distributed
from colman.rl.strategies.hogwild.strategy import Hogwild
from colman.rl.strategy import Reporter, StrategyBase


def strategy_class(settings: TrainSettings) -> type[StrategyBase]:
    """The strategy of the run's ``train`` config: distributed when ``--distributed``, else ``--trainer``."""
    cfg = settings.train
    if cfg.distributed:
        return Distributed
    return Batched if cfg.trainer == "batched" else Hogwild


def make_strategy(
    settings: TrainSettings, problem: Problem, report: Reporter, *, group: Any = None, on_update: Any = None,
    record: bool = False,
) -> StrategyBase:  # fmt: skip
    """The run's strategy; ``group``, ``on_update`` and ``record``: the distributed strategy's (see
    :class:`~colman.rl.strategies.distributed.strategy.Distributed`)."""
    cls = strategy_class(settings)
    if cls is Distributed:
        return Distributed(settings, problem, report, group=group, on_update=on_update, record=record)
    return cls(settings, problem, report)
