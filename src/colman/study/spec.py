"""A study's spec: ``study.toml`` in a folder of config files (docs/study.md).

::

    [study]                       # what is compared, and under which budget
    title = "..."                 # the report's heading
    about = "..."                 # the chosen configuration and why (copied into the report)
    trainer = "hogwild"           # [train] trainer of every run (a plain value, passed through)
    episodes = 2000               # training episodes per run (the budget)
    common = "common.toml"        # config file every run starts from (optional)
    seeds = [1, 2, 3]             # train every run once per seed, as runs/<run>-s<seed> (optional; absent: one
                                  # run each, runs/<run>, with its config's [run] seed)

    [eval]                        # how each final checkpoint is scored
    splits = ["val", "test"]
    episodes = 40                 # fixed episodes per scene (the first N of the fixed list)
    baselines = ["random"]        # reference agents scored on the same episodes (optional)
    targets = ["seen", "unseen"]  # target-class splits scored for each scene split (optional; absent: the run's own)

    [[step]]                      # a command run before the runs (collect, finetune-clip), optional
    name = "frames"
    command = "collect"
    config = "collect.toml"

    [[run]]                       # one training run per entry
    name = "sync"
    config = "sync.toml"          # merged over `common` (its tables win)
    paper = "CNN-D"               # the paper's experiment to set beside it (optional)
    args = ["--clip-checkpoint", "{clip}"]   # extra options; {step} is that step's output (optional)

Every problem is a :class:`~colman.errors.ConfigError` naming the file and the fix.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path
from typing import Any

from colman.errors import ConfigError

SPEC_FILE = "study.toml"
#: The commands a step may run, and what its output (``{name}`` in later arguments) is.
STEP_COMMANDS = ("collect", "finetune-clip")
#: Reference agents a study may score beside its runs (``colman eval --agent``).
BASELINES = ("random", "expert")
#: Target-class splits an evaluation may score (``colman eval --target-split``; docs/task.md).
TARGET_SPLITS = ("seen", "unseen")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclasses.dataclass(frozen=True)
class StepSpec:
    name: str  # the step's run name (and {name} in later arguments)
    command: str  # collect | finetune-clip
    config: Path | None  # its --config file
    args: tuple[str, ...]  # extra options


@dataclasses.dataclass(frozen=True)
class RunSpec:
    name: str  # the training run's name in the study's runs folder
    config: Path | None  # config file merged over the study's common file
    paper: str | None  # the paper's experiment (CNN-D, CLIP-D-WT, ...) set beside it in the report
    args: tuple[str, ...]  # extra `colman train` options


@dataclasses.dataclass(frozen=True)
class Unit:
    """One training run of a study: a ``[[run]]`` entry with one of the study's seeds."""

    name: str  # its folder in the study's runs/ (``<run>-s<seed>``; the run's name in a study without seeds)
    run: RunSpec  # the configuration it trains
    seed: int | None  # its [run] seed; None: the config's own (a study without ``seeds``)


@dataclasses.dataclass(frozen=True)
class EvalSpec:
    splits: tuple[str, ...]  # val and/or test
    episodes: int  # fixed episodes per scene
    scenes: dict[str, str]  # split -> scenes scored instead of the split's (small test studies)
    workers: int  # evaluation processes
    baselines: tuple[str, ...]  # reference agents scored on the same episodes (random, expert)
    targets: tuple[str, ...] = ()  # target-class splits (seen, unseen) per scene split; () = the run's own targets


@dataclasses.dataclass(frozen=True)
class StudySpec:
    folder: Path  # the spec's folder (relative config paths are relative to it)
    name: str  # the folder's name
    title: str
    about: str
    trainer: str
    episodes: int
    common: Path | None
    eval: EvalSpec
    steps: tuple[StepSpec, ...]
    runs: tuple[RunSpec, ...]
    seeds: tuple[int, ...] = ()  # each run trained once per seed; (): once, with its config's seed

    def units(self, only: str | None = None) -> list[Unit]:
        """The training runs in the order they run: each ``[[run]]`` once per seed (``only``: that run's, or the
        one unit of that name)."""
        out = [Unit(f"{r.name}-s{s}", r, s) for r in self.runs for s in self.seeds] if self.seeds else [
            Unit(r.name, r, None) for r in self.runs]  # fmt: skip
        return [u for u in out if only is None or only in (u.name, u.run.name)]


def _table(data: Any, where: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table")
    return data


def _keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise ConfigError(f"{where} has unknown key(s) {', '.join(extra)}; it takes {', '.join(sorted(allowed))}")


def _str(table: dict[str, Any], key: str, where: str, default: str | None = None) -> str:
    value = table.get(key, default)
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{where}.{key} must be a non-empty string")
    return value


def _int(table: dict[str, Any], key: str, where: str, default: int | None = None) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{where}.{key} must be a positive integer, got {value!r}")
    return value


def _file(folder: Path, value: Any, where: str) -> Path | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a file name (a string)")
    path = (folder / value).resolve()
    if not path.is_file():
        raise ConfigError(f"{where}: no file {path}; put it in the study folder or fix the name")
    return path


def _args(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(a, str) for a in value):
        raise ConfigError(f"{where}.args must be a list of strings (command-line options)")
    return tuple(value)


def _name(value: str, where: str, seen: set[str]) -> str:
    if not _NAME.match(value):
        raise ConfigError(f"{where}.name {value!r} must be letters, digits, '.', '_' or '-' (a folder name)")
    if value in seen:
        raise ConfigError(f"{where}.name {value!r} is used twice; give each step and run its own name")
    seen.add(value)
    return value


def load_spec(folder: str | Path) -> StudySpec:
    """Read and check ``folder/study.toml``."""
    folder = Path(folder).expanduser()
    path = folder / SPEC_FILE if folder.is_dir() else folder
    if not path.is_file():
        raise ConfigError(f"no study spec {path}; give a study folder holding {SPEC_FILE} (e.g. configs/study/heads)")
    folder = path.parent.resolve()
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"study spec {path} is not valid TOML ({e}); fix the file") from None
    where = str(path)
    _keys(data, {"study", "eval", "step", "run"}, where)
    study = _table(data.get("study", {}), f"{where} [study]")
    _keys(study, {"title", "about", "trainer", "episodes", "common", "seeds"}, f"{where} [study]")
    seeds = study.get("seeds", [])
    if (not isinstance(seeds, list) or any(isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in seeds)
            or len(set(seeds)) != len(seeds) or ("seeds" in study and not seeds)):  # fmt: skip
        raise ConfigError(f"{where} [study].seeds must be a list of distinct seeds (integers >= 0), e.g. [1, 2, 3], "
                          f"or left out to train each run once; got {seeds!r}")  # fmt: skip
    ev = _table(data.get("eval", {}), f"{where} [eval]")
    _keys(ev, {"splits", "episodes", "scenes", "workers", "baselines", "targets"}, f"{where} [eval]")
    splits = ev.get("splits", ["val", "test"])
    if not isinstance(splits, list) or not splits or any(s not in ("val", "test") for s in splits):
        raise ConfigError(f"{where} [eval].splits must be a list of 'val' and/or 'test', got {splits!r}")
    scenes = _table(ev.get("scenes", {}), f"{where} [eval].scenes")
    if any(k not in splits or not isinstance(v, str) for k, v in scenes.items()):
        raise ConfigError(f"{where} [eval].scenes maps a split in [eval].splits to scene names (a string)")
    baselines = ev.get("baselines", [])
    if not isinstance(baselines, list) or any(b not in BASELINES for b in baselines):
        raise ConfigError(f"{where} [eval].baselines must be a list of {', '.join(BASELINES)}, got {baselines!r}")
    targets = ev.get("targets", [])
    if (not isinstance(targets, list) or any(t not in TARGET_SPLITS for t in targets)
            or len(set(targets)) != len(targets) or ("targets" in ev and not targets)):  # fmt: skip
        raise ConfigError(f"{where} [eval].targets must be a list of 'seen' and/or 'unseen' (each once; the target "
                          f"class splits of docs/task.md), or left out to score the run's own targets; got {targets!r}")  # fmt: skip
    eval_spec = EvalSpec(tuple(splits), _int(ev, "episodes", f"{where} [eval]", 40), dict(scenes),
                         _int(ev, "workers", f"{where} [eval]", 1), tuple(baselines), tuple(targets))  # fmt: skip
    seen: set[str] = set()
    steps = []
    for i, raw in enumerate(data.get("step", [])):
        w = f"{where} [[step]] {i + 1}"
        t = _table(raw, w)
        _keys(t, {"name", "command", "config", "args"}, w)
        command = _str(t, "command", w)
        if command not in STEP_COMMANDS:
            raise ConfigError(f"{w}.command {command!r} is not one of {', '.join(STEP_COMMANDS)}")
        steps.append(StepSpec(_name(_str(t, "name", w), w, seen), command, _file(folder, t.get("config"), w + ".config"),
                              _args(t.get("args"), w)))  # fmt: skip
    runs = []
    for i, raw in enumerate(data.get("run", [])):
        w = f"{where} [[run]] {i + 1}"
        t = _table(raw, w)
        _keys(t, {"name", "config", "paper", "args"}, w)
        paper = t.get("paper")
        if paper is not None and not isinstance(paper, str):
            raise ConfigError(f"{w}.paper must be the paper's experiment name, e.g. 'CNN-D'")
        runs.append(RunSpec(_name(_str(t, "name", w), w, seen), _file(folder, t.get("config"), w + ".config"), paper,
                            _args(t.get("args"), w)))  # fmt: skip
    if not runs:
        raise ConfigError(f"{where} has no [[run]] entries; a study trains at least one run")
    for run in runs if seeds else ():  # a seeded run's folders are <run>-s<seed>: no other name may be one of them
        for seed in seeds:
            if (unit := f"{run.name}-s{seed}") in seen:
                raise ConfigError(f"{where}: run {run.name}'s seed {seed} trains in runs/{unit}, the name of another "
                                  "step or run; rename one of them")  # fmt: skip
    step_names = {s.name for s in steps}
    for item in (*steps, *runs):
        for arg in item.args:
            for ref in re.findall(r"\{([^}]*)\}", arg):
                if ref not in step_names:
                    raise ConfigError(f"{where}: {item.name}'s argument {arg!r} names no step {{{ref}}}; "
                                      f"steps: {', '.join(sorted(step_names)) or 'none'}")  # fmt: skip
    return StudySpec(
        folder=folder,
        name=folder.name,
        title=str(study.get("title", folder.name)),
        about=str(study.get("about", "")).strip(),
        trainer=_str(study, "trainer", f"{where} [study]", "hogwild"),
        episodes=_int(study, "episodes", f"{where} [study]"),
        common=_file(folder, study.get("common"), f"{where} [study].common"),
        eval=eval_spec,
        steps=tuple(steps),
        runs=tuple(runs),
        seeds=tuple(seeds),
    )


def steps_needed(spec: StudySpec, only: str | None = None) -> set[str]:
    """The steps to run before the runs: all of them, or with ``only`` those that run's options name as
    ``{step}``, and the steps those steps name in turn (a finetune step's ``{frames}``). A run that names no step
    (a CNN run beside CLIP runs) then starts without waiting for the CLIP to be made."""
    if only is None:
        return {step.name for step in spec.steps}
    args = {step.name: step.args for step in spec.steps}
    named = lambda options: {n for n in args if any("{" + n + "}" in a for a in options)}  # noqa: E731
    todo = named(next(u.run.args for u in spec.units(only)))
    needed: set[str] = set()
    while todo:
        name = todo.pop()
        if name not in needed:
            needed.add(name)
            todo |= named(args[name])
    return needed
