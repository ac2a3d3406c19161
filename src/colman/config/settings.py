"""One typed bundle of config sections per command: what a job's library entry point is handed.

A bundle is a frozen dataclass whose fields are the command's sections, in the order ``--print-config``,
``config.json`` and ``--help`` list them; a function that needs only some sections takes those, typed. A bundle
is also a read-only mapping {section: config} for the code that handles every section alike (the run
directory's ``config.json``, ``--print-config``, TensorBoard's hyper-parameters, checkpoints' ``configs``).

A section left out when a bundle is built gets its defaults (``EmissionsConfig`` reads its environment variables
then, as on the command line).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Self

from colman.config.collect import CollectConfig
from colman.config.core import ConfigBase
from colman.config.eval import EvalConfig
from colman.config.finetune import FinetuneConfig
from colman.config.model import ModelConfig
from colman.config.record import RecordConfig
from colman.config.run import EmissionsConfig, RunConfig
from colman.config.sim import SimConfig
from colman.config.task import TaskConfig
from colman.config.train import A3CConfig, DaggerConfig


def _section(cls: type[ConfigBase]) -> Any:
    """A bundle field holding ``cls``; left out, it is ``cls``'s defaults (``from_dict``: environment included)."""
    return dataclasses.field(default_factory=lambda: cls.from_dict(None))


@dataclass(frozen=True)
class Settings(Mapping[str, ConfigBase]):
    """Base of the bundles: the sections as typed fields, and as a mapping {section: config}."""

    @classmethod
    def classes(cls) -> tuple[type[ConfigBase], ...]:
        """The config class of each section, in order (the command's sections)."""
        hints = typing.get_type_hints(cls)
        return tuple(hints[f.name] for f in dataclasses.fields(cls))

    @classmethod
    def from_configs(cls, configs: Mapping[str, ConfigBase]) -> Self:
        """The bundle of ``configs`` {section: config}; missing sections get their defaults.

        A section the command does not have, or a config of the wrong class, is a programming error (TypeError):
        user input has been checked by :func:`colman.config.core.build_configs` before it gets here.
        """
        if isinstance(configs, cls):
            return configs
        names = [f.name for f in dataclasses.fields(cls)]
        extra = sorted(set(configs) - set(names))
        if extra:
            raise TypeError(f"{cls.__name__} has no section(s) {', '.join(extra)}; it has {', '.join(names)}")
        given: dict[str, ConfigBase] = {}
        for name, kind in zip(names, cls.classes(), strict=True):
            value = configs.get(name)
            if value is None:
                continue
            if not isinstance(value, kind):
                raise TypeError(f"{cls.__name__}.{name} must be a {kind.__name__}, not {type(value).__name__}")
            given[name] = value
        return cls(**given)

    @classmethod
    def from_recorded(cls, configs: Mapping[str, Mapping[str, Any]]) -> Self:
        """The bundle of the sections a run or checkpoint recorded ({section: ``to_dict()``}: ``config.json``'s
        ``configs``, a checkpoint's ``configs``); sections the bundle does not have are skipped, those the record
        lacks get their defaults."""
        by_section = {c.section: c for c in cls.classes()}
        return cls.from_configs({s: by_section[s].from_recorded(d) for s, d in configs.items() if s in by_section})

    def replace(self, **sections: ConfigBase) -> Self:
        """A copy with some sections replaced (``settings.replace(run=settings.run.replace(name=...))``)."""
        return dataclasses.replace(self, **sections)

    # ---- the mapping view: {section: config}, in field order ---------------------------------------------------
    def __getitem__(self, section: str) -> ConfigBase:
        if section not in {f.name for f in dataclasses.fields(self)}:
            raise KeyError(section)
        value: ConfigBase = getattr(self, section)
        return value

    def __iter__(self) -> Iterator[str]:
        return iter([f.name for f in dataclasses.fields(self)])

    def __len__(self) -> int:
        return len(dataclasses.fields(self))


@dataclass(frozen=True)
class TrainSettings(Settings):
    """``colman train``: run, simulator, task, model, A3C, DAgger, emissions."""

    run: RunConfig = _section(RunConfig)
    sim: SimConfig = _section(SimConfig)
    task: TaskConfig = _section(TaskConfig)
    model: ModelConfig = _section(ModelConfig)
    train: A3CConfig = _section(A3CConfig)
    dagger: DaggerConfig = _section(DaggerConfig)
    emissions: EmissionsConfig = _section(EmissionsConfig)


@dataclass(frozen=True)
class EvalSettings(Settings):
    """``colman eval``: run, simulator, task, evaluation, recordings, emissions."""

    run: RunConfig = _section(RunConfig)
    sim: SimConfig = _section(SimConfig)
    task: TaskConfig = _section(TaskConfig)
    eval: EvalConfig = _section(EvalConfig)
    record: RecordConfig = _section(RecordConfig)
    emissions: EmissionsConfig = _section(EmissionsConfig)


@dataclass(frozen=True)
class CollectSettings(Settings):
    """``colman collect``: run, simulator, collection, emissions."""

    run: RunConfig = _section(RunConfig)
    sim: SimConfig = _section(SimConfig)
    collect: CollectConfig = _section(CollectConfig)
    emissions: EmissionsConfig = _section(EmissionsConfig)


@dataclass(frozen=True)
class FinetuneSettings(Settings):
    """``colman finetune-clip``: run, fine-tuning, emissions."""

    run: RunConfig = _section(RunConfig)
    finetune: FinetuneConfig = _section(FinetuneConfig)
    emissions: EmissionsConfig = _section(EmissionsConfig)
