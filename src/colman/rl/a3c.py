"""Where the training loop lived before it was split: kept so that older imports (``colman.rl.a3c.Trainer``)
still work. The loop is :mod:`colman.rl.loop`, the hogwild update :mod:`colman.rl.strategies.hogwild.strategy`."""

from colman.rl.loop import Trainer, TrainResult, build_seeded_model, train
from colman.rl.strategies.hogwild.strategy import STOP_GRACE_S, resolve_workers, stop_processes

__all__ = ["STOP_GRACE_S", "TrainResult", "Trainer", "build_seeded_model", "resolve_workers", "stop_processes", "train"]
