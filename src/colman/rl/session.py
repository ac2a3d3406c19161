"""``colman train`` as one library call: open (or resume) the run, train, report.

Resuming continues the run with the configs it was started with (config.json); only the options that say how
long and how the run goes (episodes, workers, checkpoint/log/validation intervals, emissions) may change, and
changing anything that defines the experiment (model, task, learning rates ...) is an error.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from rich.console import Console

from colman.config.core import ConfigBase
from colman.errors import ConfigError
from colman.rl.a3c import Trainer, TrainResult
from colman.tracking.run import open_run, read_run_config

#: Fields a resumed run may change.
RESUME_MAY_CHANGE = {
    "train": {"episodes", "workers", "serial", "checkpoint_every", "log_every", "val_every", "val_episodes"},
    "emissions": {"emissions", "country_iso_code", "pue", "measure_secs"},
    "run": {"name", "runs_dir"},
}


def default_run_name(configs: Mapping[str, ConfigBase]) -> str:
    """The paper's experiment name (CNN-S, CNN-D, CLIP-S-WOT, CLIP-D-WOT, CLIP-D-WT; other heads suffixed)."""
    if getattr(configs.get("train"), "problem", "furnlift") == "toy":
        return "toy"
    try:
        from colman.tracking.emissions_report import experiment_name

        return experiment_name({k: v.to_dict() for k, v in configs.items()}) or "train"
    except ImportError:  # pragma: no cover - the emissions report ships with colman
        return "train"


def _given(cfg: ConfigBase) -> dict[str, Any]:
    """Fields whose value differs from the class default (what the user passed, as far as we can tell)."""
    out = {}
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        value = getattr(cfg, f.name)
        if value != default and not (isinstance(default, list) and list(value) == default):
            out[f.name] = value
    return out


def resumed_configs(stored: Mapping[str, Mapping[str, Any]], given: Mapping[str, ConfigBase]) -> dict[str, ConfigBase]:
    """The stored configs of a run plus the allowed changes passed now; a forbidden change is a ConfigError."""
    out: dict[str, ConfigBase] = {}
    for section, cfg in given.items():
        base = dict(stored.get(section) or {})
        known = {f.name for f in dataclasses.fields(cfg)}  # type: ignore[arg-type]
        base = {k: v for k, v in base.items() if k in known}  # fields added since the run started: defaults
        for name, value in _given(cfg).items():
            if name in RESUME_MAY_CHANGE.get(section, set()):
                base[name] = value
            elif base.get(name, value) != value:
                flag = "--" + name.replace("_", "-")
                raise ConfigError(
                    f"cannot change {section}.{name} when resuming (the run has {base.get(name)!r}); "
                    f"drop {flag}, or start a new run"
                )
        out[section] = type(cfg).from_dict(base)
    return out


def run_training(
    configs: dict[str, ConfigBase], *, resume: str | None = None, progress: bool = True
) -> tuple[TrainResult, str]:
    """Train a new run, or continue run ``resume``; returns the result and the run directory."""
    run_cfg = configs["run"]
    console = Console(stderr=True)
    if resume:
        from pathlib import Path

        stored = read_run_config(Path(run_cfg.runs_dir) / resume)  # type: ignore[attr-defined]
        if stored.get("kind") != "train":
            raise ConfigError(f"run {resume} is a {stored.get('kind')!r} run, not a training run; check --resume")
        configs = resumed_configs(stored["configs"], configs)
        configs["run"] = configs["run"].replace(name=resume)
        if configs["train"].distributed:  # type: ignore[attr-defined]  # (it cannot be changed on resume)
            raise ConfigError(
                f"run {resume} was trained with --distributed; resume it the same way, under torchrun or srun: "
                f"colman train --distributed --resume {resume}"
            )
    problem = configs["train"].problem  # type: ignore[attr-defined]
    with open_run("train", configs, resume=bool(resume), default_name=default_run_name(configs)) as run:
        trainer = Trainer(configs, run, problem=problem, progress=progress)
        if resume:
            console.print(f"resuming {run.dir} at episode {trainer.done} of {configs['train'].episodes}")  # type: ignore[attr-defined]
        else:
            console.print(f"training run {run.dir}")
        result = trainer.train()
        console.print(
            f"done: {result.episodes} episodes, {result.agent_steps} agent-steps, {result.updates} updates in "
            f"{result.seconds:.1f} s; checkpoint {result.checkpoint}"
            + (f"; {result.workers_replaced} worker(s) replaced" if result.workers_replaced else "")
        )
        return result, str(run.dir)
