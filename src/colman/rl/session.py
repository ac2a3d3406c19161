"""``colman train`` as one library call: open (or resume) the run, train, report (:func:`run_training`; one rank
of ``--distributed``: :func:`run_distributed`), both through one run preparation (:func:`prepare_run`).

Resuming continues the run with the configs it was started with (config.json); only the options that say how
long and how the run goes (episodes, workers, checkpoint/log/validation intervals, emissions) may change, and
changing anything that defines the experiment (model, task, learning rates ...) is an error.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from rich.console import Console
from torch import nn

from colman.config.core import ConfigBase, field_default
from colman.config.settings import TrainSettings
from colman.errors import ColmanError, ConfigError, StoppedError
from colman.rl.checkpoint import check_encoder, is_policy_file, load_checkpoint
from colman.rl.loop import Trainer, TrainResult, build_seeded_model
from colman.rl.strategies import strategy_class
from colman.rl.strategies.distributed.launch import choose_backend, detect_launch, process_group
from colman.threads import pin_role, threads_for, use_threads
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
    """Fields whose value differs from the class default (what the user passed, as far as we can tell), less those
    derived from an "auto" default (``rollout`` 0: the trainer's)."""
    out = {}
    derived = cfg.derived_fields()
    for f in dataclasses.fields(cfg):
        if f.name in derived:
            continue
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


def check_resumable(run_dir: Any, name: str, episodes: int) -> dict[str, Any] | None:
    """Refuse, before anything is written, a resume that would not continue the run; returns the checkpoint it
    continues from (``checkpoints/last.pt``, read here once for the whole command), None when there is none.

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
        return None
    ck = load_checkpoint(last)
    done = int(ck["counters"].get("episodes", 0))
    if episodes <= done:
        raise ConfigError(
            f"run {name} has trained {done} episodes already (--episodes {episodes}); "
            f"pass --episodes N with N > {done} to train it further"
        )
    return ck


def prepare_run(
    settings: TrainSettings, resume: str | None, explicit: Mapping[str, set[str]] | None = None
) -> tuple[TrainSettings, dict[str, Any] | None]:
    """The configs of the run and the checkpoint it continues from (None: a new run, or none yet), for
    :func:`run_training` and :func:`run_distributed` alike: a resumed run keeps its stored configs with the
    changes it may take; a new one is refused a policy checkpoint as CLIP weights and stores absolute paths."""
    if not resume:
        refuse_policy_as_clip(settings)
        return absolute_model_paths(settings), None
    runs_dir = Path(settings.run.runs_dir)
    stored = read_run_config(runs_dir / resume)
    if stored.get("kind") != "train":
        raise ConfigError(f"run {resume} is a {stored.get('kind')!r} run, not a training run; check --resume")
    out = resumed_configs(stored["configs"], settings, explicit)
    out = out.replace(run=out.run.replace(name=resume))
    if out.train.distributed and not settings.train.distributed:  # (it cannot be changed on resume)
        raise ConfigError(
            f"run {resume} was trained with --distributed; resume it the same way, under torchrun or srun: "
            f"colman train --distributed --resume {resume}"
        )
    return out, check_resumable(runs_dir / resume, resume, out.train.episodes)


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
    settings, checkpoint = prepare_run(settings, resume, explicit)
    problem = settings.train.problem
    model = build_seeded_model(settings, problem)  # a bad model setting stops here: no run directory is made
    strategy_class(settings).check_capacity(settings, model)  # e.g. a worker count the machine cannot run
    if checkpoint is not None:  # a replaced CLIP file is refused before the run is reopened
        check_encoder(model, checkpoint)
    made = NewRun.before(runs_dir, settings.run.name) if not resume else None
    opened: list[str] = []
    try:
        with open_run("train", settings, resume=bool(resume), default_name=default_run_name(settings)) as run:
            opened.append(run.name)
            try:
                trainer = Trainer(settings, run, problem=problem, progress=progress, model=model,
                                  checkpoint=checkpoint)  # fmt: skip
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


def run_distributed(
    settings: TrainSettings,
    *,
    resume: str | None = None,
    progress: bool = True,
    on_update: Callable[[int, nn.Module, Any], None] | None = None,
    explicit: Mapping[str, set[str]] | None = None,
    record: bool = False,
) -> tuple[TrainResult, str | None]:
    """``colman train --distributed``: train (or resume) as one rank of the group (the launch:
    :mod:`colman.rl.strategies.distributed.launch`); returns the TrainResult and, on rank 0, the run directory.

    Every rank calls this with the same command line; rank 0 alone prepares and opens the run and sends its
    configs to the others. ``on_update(update, model, batch)`` runs on every rank after each update (and with
    update 0 once the ranks hold rank 0's starting weights); ``batch`` is the rank's rollout
    (:class:`colman.rl.strategies.batched.loss.Batch`) with ``record``, else None: tests compare the ranks.
    """
    use_threads(threads_for("rank"))  # its share of the node's CPUs, whatever OMP_NUM_THREADS says
    launch = detect_launch()
    backend = choose_backend()
    console = Console(stderr=True)
    with process_group(launch, backend) as group, contextlib.ExitStack() as stack:
        box: dict[str, Any] = {}

        def start_run() -> dict[str, dict[str, Any]]:
            resolved, box["checkpoint"] = prepare_run(settings, resume, explicit)
            describe = {"distributed": {"world_size": group.world, "backend": backend, "launcher": launch.source}}
            box["run"] = stack.enter_context(
                open_run(
                    "train", resolved, resume=bool(resume), default_name=default_run_name(resolved), describe=describe
                )  # fmt: skip
            )
            return {section: cfg.to_dict() for section, cfg in resolved.items()}

        shared = group.share(start_run if group.rank == 0 else None)
        mine = TrainSettings.from_configs({s: type(settings[s]).from_dict(d) for s, d in shared.items()})
        run = box.get("run")
        trainer = Trainer(mine, run, problem=mine.train.problem, progress=progress, checkpoint=box.get("checkpoint"),
                          group=group, on_update=on_update, record=record)  # fmt: skip
        if run is not None:
            what = f"resuming {run.dir} at episode {trainer.done}" if run.resumed else f"training run {run.dir}"
            console.print(
                f"{what} on {group.world} rank(s) ({launch.source}, {backend}, "
                f"{mine.train.envs} environment(s) per rank)"
            )
        result = trainer.train()
        if run is not None:
            console.print(
                f"done: {result.episodes} episodes, {result.agent_steps} agent-steps, {result.updates} updates in "
                f"{result.seconds:.1f} s on {group.world} rank(s); checkpoint {result.checkpoint}"
            )
        return result, str(run.dir) if run is not None else None
