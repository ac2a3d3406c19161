"""Run a study: its steps, then every training run not finished, then the evaluations, then the report.

Every piece of work is one ``colman`` command run as a subprocess of this one (``python -m colman.cli.app ...``),
the command a user would type: the study adds no second way to train or score, a run resumes through
``colman train --resume`` exactly as by hand, each command starts with a fresh process (its worker pool, threads
and memory go when it ends, and a run that fails stops the study with that command's own one-line error), and the
report can list the commands that made it. The cost, a second or two of start-up per command, is nothing beside a
run of 40 minutes.

What is finished is read from the study's folder (:mod:`colman.study.state`): a finished step, run or evaluation
is not done again; a run with a checkpoint short of the budget resumes; a run folder without a checkpoint (stopped
while starting) is moved aside (``<name>.interrupted-K``) and started again, as is an unfinished evaluation
(``colman eval`` has no resume), so nothing is deleted.

Ctrl-C reaches the running command too (same process group): it saves what it has, the study stops, and the same
``colman study run`` continues. SIGTERM to the study is passed on to the running command. A ``kill -9`` of the
study takes the running command with it (and the command's workers with the command): a rerun finds nobody
holding the run it continues.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.core import build_configs, load_config_file
from colman.errors import ColmanError, ConfigError
from colman.processes import PARENT_ENV
from colman.study.report import write_report
from colman.study.spec import StudySpec, Unit, steps_needed
from colman.study.state import baseline_name, eval_name, final_checkpoint, target_splits, time_left
from colman.tracking.atomic import atomic_write_bytes, atomic_write_text
from colman.tracking.lock import RUN_LOCK, live_holder

#: Sections of a run's config that `colman eval --checkpoint` needs to score it on the same fixed episodes.
EVAL_SECTIONS = ("sim", "task", "emissions")


def default_out(spec: StudySpec) -> Path:
    return Path("studies") / spec.name


def merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Config tables of ``top`` over those of ``base`` (key by key inside a table)."""
    out = {k: dict(v) for k, v in base.items()}
    for section, table in top.items():
        out.setdefault(section, {}).update(table)
    return out


def run_config(spec: StudySpec, run_name: str, seed: int | None = None) -> dict[str, dict[str, Any]]:
    """The config a run trains with: the spec's common file, the run's file over it, the study's trainer and
    (``seed``, one of the study's seeds) its [run] seed."""
    run = next(r for r in spec.runs if r.name == run_name)
    data = load_config_file(spec.common) if spec.common else {}
    if run.config:
        data = merge(data, load_config_file(run.config))
    if any(f.name == "trainer" for f in dataclasses.fields(A3CConfig)):
        data.setdefault("train", {})["trainer"] = spec.trainer
    elif spec.trainer != "hogwild":
        raise ConfigError(
            f"the study asks for trainer {spec.trainer!r}, but this colman has only the hogwild trainer (no "
            f'[train] trainer option); set [study] trainer = "hogwild"'
        )
    if "episodes" in data.get("train", {}):
        raise ConfigError(f"run {run_name}: [train] episodes is the study's budget; set it as [study] episodes")
    if seed is not None:
        data.setdefault("run", {})["seed"] = seed
    return data


def check_run_config(name: str, data: dict[str, dict[str, Any]], args: list[str] | tuple[str, ...] = ()) -> None:
    """Build the configs `colman train` would build from ``data`` and the run's string options in ``args`` (such
    as ``--clip-checkpoint``, which a text goal with the CNN needs): a bad key or value is an error now."""
    sections = (RunConfig, SimConfig, TaskConfig, ModelConfig, A3CConfig, DaggerConfig, EmissionsConfig)
    build_configs(sections, data, _string_options(sections, list(args)),
                  source=f"run {name}'s config (the study's common file and its own)")  # fmt: skip


def _string_options(sections: tuple[type, ...], args: list[str]) -> dict[str, dict[str, Any]]:
    """{section: {field: value}} of the ``--option VALUE`` / ``--option=VALUE`` pairs in ``args`` that set a string
    option of ``sections``; other arguments are left to the command itself to check."""
    flags = {}
    for c in sections:
        for f in dataclasses.fields(c):
            cli = f.metadata.get("cli")
            if cli != "" and "str" in str(f.type):
                flags[f"--{(cli or f.name).replace('_', '-')}"] = (c.section, f.name)  # type: ignore[attr-defined]
    pairs = [tuple(a.split("=", 1)) for a in args if a.startswith("--") and "=" in a]
    pairs += [(a, b) for a, b in zip(args, args[1:], strict=False) if "=" not in a and not b.startswith("--")]
    out: dict[str, dict[str, Any]] = {}
    for flag, value in pairs:
        if flag in flags:
            section, field = flags[flag]
            out.setdefault(section, {})[field] = value
    return out


def _command(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "colman.cli.app", *args]


def _move_aside(path: Path) -> Path:
    k = 1
    while (target := path.with_name(f"{path.name}.interrupted-{k}")).exists():
        k += 1
    path.rename(target)
    return target


#: The ``colman`` entry point run in this process: ``main(argv) -> exit status`` (``colman.cli.app.main``, which the
#: CLI hands in, so that the library never imports the CLI).
CommandMain = Callable[[list[str]], int]


def _run_command(args: list[str], log: Path, echo: Callable[[str], None], in_process: CommandMain | None = None
                 ) -> None:  # fmt: skip
    """Run one colman command; a failure stops the study with one line naming the command.

    ``in_process``: call this entry point in this process instead (the serial mode: tests, debugging).
    """
    echo("$ colman " + shlex.join(args))
    t0 = time.time()
    received: list[int] = []
    if in_process is not None:
        rc = in_process(list(args))  # Ctrl-C inside it: it saves, and returns 130
    else:
        proc = subprocess.Popen(_command(args), env={**os.environ, PARENT_ENV: str(os.getpid())})  # dies with us

        def on_term(signum: int, frame: Any) -> None:
            if not received:
                received.append(signum)
                proc.send_signal(signal.SIGTERM)  # the command saves what it has, as on Ctrl-C

        previous = signal.signal(signal.SIGTERM, on_term) if _main_thread() else None
        try:
            while True:
                try:
                    rc = proc.wait()
                    break
                except KeyboardInterrupt:  # Ctrl-C reached the command too (same process group): let it save
                    received.append(signal.SIGINT)
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
    line = {
        "args": args,
        "rc": rc,
        "seconds": round(time.time() - t0, 1),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    with log.open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(line) + "\n")
    if received or rc in (130, 143, -signal.SIGINT, -signal.SIGTERM):
        raise KeyboardInterrupt
    if rc != 0:
        raise ColmanError(f"colman {shlex.join(args)} failed (exit {rc}, its error is above); fix it and run the "
                          f"study again: finished work is kept")  # fmt: skip


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _substitute(args: tuple[str, ...], outputs: dict[str, str]) -> list[str]:
    out = []
    for a in args:
        for name, value in outputs.items():
            a = a.replace("{" + name + "}", value)
        out.append(a)
    return out


def step_outputs(spec: StudySpec, out: Path) -> dict[str, str]:
    """{step name: its output}: a collect step's dataset folder, a finetune-clip step's checkpoint."""
    res = {}
    for step in spec.steps:
        if step.command == "collect":
            res[step.name] = str((out / "data" / step.name).resolve())
        else:
            res[step.name] = str((out / "runs" / step.name / "clip_best.pt").resolve())
    return res


def _write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def run_study(spec: StudySpec, out: Path, *, echo: Callable[[str], None] = print, only: str | None = None,
              in_process: CommandMain | None = None) -> Path:  # fmt: skip
    """Do what is not done yet (only run ``only`` and its evaluations, if given), then write the report.

    ``in_process``: the ``colman`` entry point to run the commands with in this process (the serial mode), instead
    of subprocesses.
    """

    def call(args: list[str]) -> None:
        _run_command(args, out / "commands.jsonl", echo, in_process)

    if only is not None and not spec.units(only):
        names = [r.name for r in spec.runs] + [u.name for u in spec.units() if u.seed is not None]
        raise ConfigError(f"--only {only!r} is not a run of the study; its runs: {', '.join(names)}")
    outputs = step_outputs(spec, out)
    for r in spec.runs:  # every config problem stops the study before anything runs
        check_run_config(r.name, run_config(spec, r.name), _substitute(r.args, outputs))
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    (out / "configs").mkdir(exist_ok=True)
    (out / "done").mkdir(exist_ok=True)
    common = ["--runs-dir", str(runs_dir)]
    needed = steps_needed(spec, only)
    for step in spec.steps:
        if step.name not in needed or (out / "done" / f"{step.name}.json").is_file():
            continue
        args = [step.command, *(["--config", str(step.config)] if step.config else []), "--name", step.name, *common]
        if step.command == "collect":  # collect resumes when run again with the same --out and --name
            args += ["--out", outputs[step.name]]
        elif (runs_dir / step.name).exists():  # finetune-clip has no resume: keep the unfinished run, start again
            echo(f"moved the unfinished {step.name} aside to {_move_aside(runs_dir / step.name).name}")
        call([*args, *_substitute(step.args, outputs)])
        _write_json(out / "done" / f"{step.name}.json", {"command": args, "output": outputs[step.name]})
    for unit in spec.units(only):
        _train(spec, out, unit, outputs, call, echo)
        _evaluate(spec, out, unit, call, echo)
    for agent in spec.eval.baselines if only is None else ():
        for split in spec.eval.splits:
            for targets in target_splits(spec):
                cfg = eval_config(spec, spec.runs[0].name, split, None, agent, targets)
                _eval_command(out, baseline_name(agent, split, targets), cfg, call, echo)
    return write_report(spec, out)


Call = Callable[[list[str]], None]


def _train(spec: StudySpec, out: Path, unit: Unit, outputs: dict[str, str], call: Call, echo: Call) -> None:
    runs_dir, name = out / "runs", unit.name
    episodes, ckpt = final_checkpoint(out, name)
    if episodes >= spec.episodes:
        return
    holder = live_holder(runs_dir / name / RUN_LOCK)
    if holder is not None:  # another study (or a colman train by hand) on the same folder: leave its run alone
        raise ColmanError(f"run {name} is being trained by another process ({holder.describe()}); let it finish "
                          f"or stop it, then run the study again")  # fmt: skip
    cfg_path = out / "configs" / f"{name}.json"
    budget = ["--episodes", str(spec.episodes), "--runs-dir", str(runs_dir)]  # (with its progress bar)
    left = time_left(spec, out)
    if left is not None:
        echo(f"study: {left}")
    if ckpt is not None:
        last = ckpt.with_name("last.pt")
        if not last.is_file():  # killed between its ep<N>.pt and last.pt (same content): the resume reads last.pt
            atomic_write_bytes(last, ckpt.read_bytes())
            echo(f"{name}: restored checkpoints/last.pt from {ckpt.name} (killed between the two writes)")
        call(["train", "--resume", name, *budget])
        return
    if (runs_dir / name).exists():  # stopped before its first checkpoint: keep it, start again
        echo(f"moved {name} (no checkpoint) aside to {_move_aside(runs_dir / name).name}")
    _write_json(cfg_path, run_config(spec, unit.run.name, unit.seed))
    call(["train", "--config", str(cfg_path), "--name", name, *budget, *_substitute(unit.run.args, outputs)])


def eval_config(spec: StudySpec, run_name: str, split: str, checkpoint: Path | None, agent: str = "checkpoint",
                targets: str = "") -> dict[str, dict[str, Any]]:  # fmt: skip
    """`colman eval` config: the run's simulator and task (the same fixed episodes for every run); ``targets``
    (seen, unseen) scores that target-class split instead of the run's own targets (``--target-split``)."""
    data = run_config(spec, run_name)
    cfg = {s: dict(data[s]) for s in EVAL_SECTIONS if s in data}
    cfg.get("task", {}).pop("scenes", None)  # training scenes; eval scores the split's
    if targets:  # the split picks the classes; the fixed episode sets are keyed by them, the same for every run
        task = cfg.setdefault("task", {})
        task.pop("target", None)
        task["target_split"] = targets
    ev: dict[str, Any] = {"agent": agent, "split": split, "episodes": spec.eval.episodes, "workers": spec.eval.workers}
    if checkpoint is not None:
        ev["checkpoint"] = str(checkpoint)
    if split in spec.eval.scenes:
        ev["only_scenes"] = spec.eval.scenes[split]
    cfg["eval"] = ev
    return cfg


def _evaluate(spec: StudySpec, out: Path, unit: Unit, call: Call, echo: Call) -> None:
    runs_dir, name = out / "runs", unit.name
    episodes, ckpt = final_checkpoint(out, name)
    if ckpt is None or episodes < spec.episodes:
        raise ColmanError(f"run {name} has no final checkpoint after training; see {runs_dir / name}")
    for split in spec.eval.splits:
        for targets in target_splits(spec):
            cfg = eval_config(spec, unit.run.name, split, ckpt, targets=targets)
            _eval_command(out, eval_name(name, split, targets, episodes), cfg, call, echo)


def _eval_command(out: Path, name: str, cfg: dict[str, Any], call: Call, echo: Call) -> None:
    runs_dir = out / "runs"
    if (runs_dir / name / "results.json").is_file():
        return
    if (runs_dir / name).exists():
        echo(f"moved the unfinished {name} aside to {_move_aside(runs_dir / name).name}")
    cfg_path = out / "configs" / f"{name}.json"
    _write_json(cfg_path, cfg)
    call(["eval", "--config", str(cfg_path), "--name", name, "--runs-dir", str(runs_dir)])
