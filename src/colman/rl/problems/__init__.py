"""What the trainer trains on, by name: ``furnlift`` (the real task and models) or ``toy`` (machinery tests).

A :class:`Problem` is built from the run's settings in every process (it is cheap and picklable: a name plus the
frozen :class:`~colman.config.settings.TrainSettings`), and gives the shared model, the policy adapter over a
model, and environments per split. FurnLift's side is :mod:`~colman.rl.problems.furnlift_adapter`, the toy test
bed :mod:`~colman.rl.problems.toy`; both speak the protocols of :mod:`colman.rl.adapters`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from torch import nn

from colman.config.settings import TrainSettings
from colman.errors import ConfigError
from colman.rl.adapters import PolicyAdapter, TrainEnv
from colman.rl.problems.furnlift_adapter import FurnLiftPolicy, FurnLiftTrainEnv, build_furnlift_model
from colman.rl.problems.toy import ToyLiftEnv, ToyPolicy, ToySyncModel

PROBLEMS = ("furnlift", "toy")


@dataclass(frozen=True)
class Problem:
    name: str
    settings: TrainSettings

    def __post_init__(self) -> None:
        if self.name not in PROBLEMS:
            raise ConfigError(f"unknown training problem {self.name!r}; use one of {', '.join(PROBLEMS)}")

    def build_model(self) -> nn.Module:
        if self.name == "toy":
            return ToySyncModel(mixture=self.settings.model.mixture)
        s = self.settings
        return build_furnlift_model(s.model, s.sim, s.task)

    def policy(self, model: nn.Module) -> PolicyAdapter:
        if self.name == "toy":
            return ToyPolicy(model)  # type: ignore[arg-type]
        return FurnLiftPolicy(model)

    def make_env(self, split: str = "train", rank: int = 0, size: int | None = None) -> TrainEnv:
        """An environment over the ``split`` scenes (train: the task config's scenes; val / test: fixed sets).

        ``size``: render frames at the model's input size (84 for the CNN, 224 for CLIP ViT-B-32).
        """
        if self.name == "toy":
            return ToyLiftEnv()
        return FurnLiftTrainEnv(self.settings, split=split, rank=rank, size=size)

    def eval_keys(self, env: Any, split: str, n: int | None) -> list[Any]:
        """The fixed evaluation episodes of a split (the same for every model), as keys for ``env.reset_eval``."""
        if self.name == "toy":
            base = 1_000_000 if split == "val" else 2_000_000
            return [base + i for i in range(n if n is not None else 200)]
        return env.eval_keys(split, n)
