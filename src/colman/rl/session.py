"""``colman train`` as one library call: open (or resume) the run, train, report.

Resuming continues the run with the configs it was started with (config.json); only the options that say how
long and how the run goes (episodes, workers, checkpoint/log/validation intervals, emissions) may change, and
changing anything that defines the experiment (model, task, learning rates ...) is an error.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rich.console import Console

from colman.config.core import ConfigBase, field_default
from colman.config.settings import TrainSettings
from colman.errors import ColmanError, ConfigError, StoppedError
from colman.rl.checkpoint import check_encoder, is_policy_file, load_checkpoint
from colman.rl.loop import Trainer, TrainResult, build_seeded_model
from colman.rl.strategies.hogwild.capacity import check_worker_count
from colman.rl.strategies.hogwild.strategy import resolve_workers
from colman.threads import pin_role
from colman.tracking.emissions_report import default_run_name
from colman.tracking.logger import read_metrics
from colman.tracking.run import NewRun, open_run, read_run_config

#: Fields a resumed run may change.
RESUME_MAY_CHANGE = {
    "train": {"episodes", "workers", "serial", "checkpoint_every", "log_every", "val_every", "val_episodes"}
    | {"device", "amp", "samplers", "threads"},  # where the model and the environments run: the same numbers
    "emissions": {"emissions", "country_iso_code", "pue", "measure_secs"},
    "run": {"name", "runs_dir"},
}


def _given(cfg: ConfigBase) -> dict[str, Any]:
    """Fields whose value differs from the class default (what the user passed, as far as we can tell)."""
    out = {}
    for f in dataclasses.fields(cfg):
        default = field_default(f)
        value = getattr(cfg, f.name)
        if value != default and not (isinstance(default, list) and list(value) == default):
            out[f.name] = value
    return out


def resumed_configs(
    stored: Mapping[str, Mapping[str, Any]],
    given: Mapping[str, ConfigBase],
    explicit: Mapping[str, set[str]] | None = None,
) -> TrainSettings:
    """The stored configs of a run plus the allowed changes passed now; a forbidden change is a ConfigError.

    A change is a field whose value differs from the class default, or a field named in ``explicit``
    ({section: field names} given on the command line): ``--episodes 100000`` on resume must count even though
    100000 is the default.
    """
    out: dict[str, ConfigBase] = {}
    for section, cfg in given.items():
        base = type(cfg).upgrade_recorded(stored.get(section) or {})
        known = {f.name for f in dataclasses.fields(cfg)}
        base = {k: v for k, v in base.items() if k in known}  # fields added since the run started: defaults
        changes = _given(cfg)
        for name in sorted((explicit or {}).get(section, set()) & known):
            changes.setdefault(name, getattr(cfg, name))
        for name, value in changes.items():
            if name in RESUME_MAY_CHANGE.get(section, set()):
                base[name] = value
            elif base.get(name, value) != value:
                flag = "--" + name.replace("_", "-")
                raise ConfigError(
                    f"cannot change {section}.{name} when resuming (the run has {base.get(name)!r}); "
                    f"drop {flag}, or start a new run"
                )
        out[section] = type(cfg).from_dict(base)
    return TrainSettings.from_configs(out)


def absolute_model_paths(settings: TrainSettings) -> TrainSettings:
    """A new run stores its CLIP weight files as absolute paths: ``eval --checkpoint`` and ``--resume`` rebuild the
    model from the stored config, maybe from another folder, where a relative path would name another file."""
    model = settings.model
    changes = {}
    for name in ("clip_checkpoint", "clip_pretrained"):
        value = getattr(model, name)
        if value and Path(value).expanduser().is_file():  # a file (a tag such as "openai" stays as it is)
            changes[name] = str(Path(value).expanduser().resolve())
    return settings.replace(model=model.replace(**changes)) if changes else settings


def refuse_policy_as_clip(settings: TrainSettings) -> None:
    """A colman policy checkpoint given as CLIP weights is refused with what it is and what the option wants (the
    CLIP loader can only say that the file is not one of its own)."""
    model = settings.model
    for name, wanted in (("clip_checkpoint", ""), ("clip_pretrained", ", or open_clip weights")):
        value = getattr(model, name)
        if value and is_policy_file(value):
            flag = "--" + name.replace("_", "-")
            raise ConfigError(
                f"{flag} {value} is a colman policy checkpoint (written by colman train), not CLIP weights; {flag} "
                f"wants the clip_best.pt that colman finetune-clip writes (runs/<finetune-run>/clip_best.pt){wanted}"
            )


def check_resumable(run_dir: Any, name: str, episodes: int) -> None:
    """Refuse, before anything is written, a resume that would not continue the run.

    Without ``checkpoints/last.pt`` a run starts again from episode 0: fine when it stopped before training
    (a SIGTERM while the model was built: a requeued SLURM job must still start), but a run that has logged
    training episodes and lost them (killed before its first checkpoint) would get a second copy of its logged
    steps in metrics.jsonl and TensorBoard. With ``--episodes`` at or below the episodes already trained there is
    nothing to do, and the checkpoints would be rewritten.
    """
    last = run_dir / "checkpoints" / "last.pt"
    if not last.is_file():
        if any(int(r.get("step", 0)) > 0 for r in read_metrics(run_dir)):
            raise ConfigError(
                f"run {name} logged training episodes but has no checkpoint to continue from (it was killed "
                f"before its first --checkpoint-every); start it again under a new --name"
            )
        return
    done = int(load_checkpoint(last)["counters"].get("episodes", 0))
    if episodes <= done:
        raise ConfigError(
            f"run {name} has trained {done} episodes already (--episodes {episodes}); "
            f"pass --episodes N with N > {done} to train it further"
        )


def run_training(
    settings: TrainSettings,
    *,
    resume: str | None = None,
    progress: bool = True,
    explicit: Mapping[str, set[str]] | None = None,
) -> tuple[TrainResult, str]:
    """Train a new run, or continue run ``resume``; returns the result and the run directory.

    ``explicit``: {section: field names} the user passed (see :func:`resumed_configs`).
    """
    pin_role("train")  # the parent (validation, logging); each pool worker pins itself to 1 as well
    runs_dir = settings.run.runs_dir
    console = Console(stderr=True)
    if resume:
        stored = read_run_config(Path(runs_dir) / resume)
        if stored.get("kind") != "train":
            raise ConfigError(f"run {resume} is a {stored.get('kind')!r} run, not a training run; check --resume")
        settings = resumed_configs(stored["configs"], settings, explicit)
        settings = settings.replace(run=settings.run.replace(name=resume))
        if settings.train.distributed:  # (it cannot be changed on resume)
            raise ConfigError(
                f"run {resume} was trained with --distributed; resume it the same way, under torchrun or srun: "
                f"colman train --distributed --resume {resume}"
            )
        check_resumable(Path(runs_dir) / resume, resume, settings.train.episodes)
    else:
        refuse_policy_as_clip(settings)
        settings = absolute_model_paths(settings)
    problem = settings.train.problem
    model = build_seeded_model(settings, problem)  # a bad model setting stops here: no run directory is made
    train_cfg = settings.train
    if not train_cfg.serial:  # a count the machine cannot run is refused here too
        check_worker_count(resolve_workers(train_cfg.workers), model, extra=1 if train_cfg.val_every else 0)
    last = Path(runs_dir) / str(resume) / "checkpoints" / "last.pt"
    if resume and last.is_file():  # a replaced CLIP file is refused before the run is reopened
        check_encoder(model, load_checkpoint(last))
    made = NewRun.before(runs_dir, settings.run.name) if not resume else None
    opened: list[str] = []
    try:
        with open_run("train", settings, resume=bool(resume), default_name=default_run_name(settings)) as run:
            opened.append(run.name)
            try:
                trainer = Trainer(settings, run, problem=problem, progress=progress, model=model)
            except ColmanError:  # refused at the start (--device cuda without CUDA, ...): nothing to keep
                if made is not None:
                    made.refused = run.dir
                raise
            if resume:
                console.print(f"resuming {run.dir} at episode {trainer.done} of {settings.train.episodes}")
            else:
                console.print(f"training run {run.dir}")
            result = trainer.train()
            console.print(
                f"done: {result.episodes} episodes, {result.agent_steps} agent-steps, {result.updates} updates in "
                f"{result.seconds:.1f} s; checkpoint {result.checkpoint}"
                + (f"; {result.workers_replaced} worker(s) replaced" if result.workers_replaced else "")
            )
            return result, str(run.dir)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM, after the trainer kept what it had: say which run to continue
        if not opened:
            raise
        raise StoppedError(f"continue it with colman train --resume {opened[0]}") from None
    finally:
        if made is not None:
            made.remove_if_refused()  # after open_run closed its logs, lock and emissions tracker
