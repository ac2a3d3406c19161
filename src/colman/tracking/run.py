"""The run context every long job (collect, finetune-clip, train, eval) runs in.

``runs/<name>/`` holds:

- ``config.json``: what the job was, the resolved config of every concern, colman's version, the command line;
- ``git.txt``: the revision of the checkout colman runs from and its uncommitted diff (when it is a checkout);
- ``metrics.jsonl`` and ``tb/``: the metric log (JSONL) and the TensorBoard event files;
- ``emissions.csv``: CodeCarbon's measurement of the job (see :mod:`colman.tracking.emissions`);
- whatever the job writes itself (checkpoints, tables, datasets), always through :mod:`colman.tracking.atomic`;
- ``.run.lock``: held by the job writing the run (:mod:`colman.tracking.lock`): one writer at a time.

An existing run is never overwritten: re-using a name is an error unless the job is resumed.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import re
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import colman
from colman.config.core import ConfigBase, dump_toml
from colman.errors import ColmanError, RunExistsError
from colman.tracking.atomic import append_row, atomic_write_json, atomic_write_text, remove_stale_temps
from colman.tracking.emissions import track_emissions
from colman.tracking.experiment import make_tracker
from colman.tracking.lock import run_lock
from colman.tracking.logger import MetricLogger

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,127}$")


class Interrupted(KeyboardInterrupt):
    """Raised in the main process on SIGTERM so that ``finally`` blocks (checkpoints, emissions) run."""


@dataclass
class Run:
    """An open run directory. Use :func:`open_run` to create one."""

    dir: Path
    kind: str
    configs: Mapping[str, ConfigBase]
    resumed: bool = False
    logger: MetricLogger | None = None
    _closers: list[Any] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.dir.name

    def path(self, *parts: str) -> Path:
        return self.dir.joinpath(*parts)

    def log(self, step: int, metrics: Mapping[str, float], **extra: Any) -> None:
        if self.logger is not None:
            self.logger.log(step, metrics, **extra)

    def rewind(self, step: int) -> int:
        """A resumed run's metrics go back to its checkpoint's ``step`` (see :meth:`MetricLogger.rewind`)."""
        return self.logger.rewind(step) if self.logger is not None else 0

    def write_json(self, relpath: str, obj: Any) -> Path:
        p = self.path(relpath)
        atomic_write_json(p, obj)
        return p


def git_description(start: Path | None = None) -> str | None:
    """Revision, status and diff of the git checkout that holds colman's source, or None outside one."""
    here = start or Path(colman.__file__).resolve().parent
    try:
        top = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--show-toplevel"], capture_output=True, text=True, timeout=10
        )
        if top.returncode != 0:
            return None
        root = top.stdout.strip()

        def git(*args: str) -> str:
            return subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=30).stdout

        rev = git("rev-parse", "HEAD").strip() or "(no commits yet)"
        status = git("status", "--porcelain")
        diff = git("diff", "HEAD") if rev != "(no commits yet)" else ""
    except (OSError, subprocess.SubprocessError):
        return None
    dirty = "dirty" if status.strip() else "clean"
    return (
        f"revision: {rev}\nstate: {dirty}\nroot: {root}\n\n# git status --porcelain\n{status}\n# git diff HEAD\n{diff}"
    )


def generated_name(prefix: str, runs_dir: Path) -> str:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = f"{prefix}-{stamp}"
    name, k = base, 1
    while (runs_dir / name).exists():
        k += 1
        name = f"{base}-{k}"
    return name


@dataclass
class NewRun:
    """What a new run's start finds before it makes its folder, so that a job refused after :func:`open_run` made
    it (a setting checked only when the trainer starts) can take back what it made: nothing is left that
    ``colman emissions report runs/*`` or ``--compare`` would list as a run."""

    root: Path
    root_existed: bool
    named: Path | None  # the --name folder, when it existed (empty: open_run refuses a folder with files)
    refused: Path | None = None  # set to the run's folder when its start was refused

    @classmethod
    def before(cls, runs_dir: str | Path | None, name: str | None) -> NewRun:
        root = Path(runs_dir or "runs")
        folder = root / name if name else None
        return cls(root, root.exists(), folder if folder is not None and folder.is_dir() else None)

    def remove_if_refused(self) -> None:
        """Remove the refused run's folder (a folder the user had made is emptied, not removed), and the runs
        folder when this start made it and nothing else is in it."""
        if self.refused is None:
            return
        if self.refused == self.named:
            for entry in self.refused.iterdir():
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
        else:
            shutil.rmtree(self.refused, ignore_errors=True)
        if not self.root_existed:
            with contextlib.suppress(OSError):  # another job's run is in it now: it stays
                self.root.rmdir()


def check_run_name(name: str) -> str:
    if not _NAME_RE.match(name) or name in (".", ".."):
        raise ColmanError(
            f"run name {name!r} is not usable as a folder name; use letters, digits and . _ + - (at most 128)"
        )
    return name


def _describe(kind: str, configs: Mapping[str, ConfigBase], extra: Mapping[str, Any] | None) -> dict[str, Any]:
    return {
        "kind": kind,
        "colman_version": colman.__version__,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "argv": sys.argv,
        "python": sys.version.split()[0],
        **(dict(extra) if extra else {}),
        "configs": {section: cfg.to_dict() for section, cfg in configs.items()},
    }


def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """The ``config.json`` of a run directory, with a clear error when it is missing or unreadable."""
    p = Path(run_dir) / "config.json"
    if not p.is_file():
        raise ColmanError(f"{run_dir} is not a colman run (no config.json); give a folder made by a colman command")
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ColmanError(f"{p} is not valid JSON ({e}); the run directory is damaged") from None


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM (SLURM preemption, kill) into :class:`Interrupted` in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    fired = False

    def handler(signum: int, frame: Any) -> None:
        # Only the first signal interrupts: a second one (SLURM signals the job step and the batch script
        # forwards another) must not break the checkpoint and emissions writes that the first one started.
        nonlocal fired
        if fired:
            print(f"colman: signal {signum} received again; still saving, please wait", file=sys.stderr, flush=True)
            return
        fired = True
        raise Interrupted(f"received signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


#: The scalar tags the HParams tab compares runs on, per kind of run.
HPARAM_METRICS = {
    "train": (
        "train/success",
        "train/success_policy_alone",
        "train/md_spl",
        "train/reward",
        "val/success",
        "val/md_spl",
    ),
    "eval": ("eval/success", "eval/md_spl", "eval/ep_length", "eval/reward"),
    "finetune-clip": ("val/top1", "val/loss", "train/loss", "test/top1"),
}


def tensorboard_config(kind: str, configs: Mapping[str, ConfigBase]) -> tuple[str, dict[str, Any], list[str]]:
    """(TOML text, flat hyperparameters ``section.field``, metric tags) of a run, for TensorBoard."""
    hparams = {f"{s}.{k}": v for s, c in configs.items() for k, v in c.to_dict().items()}
    return dump_toml(configs, header=f"colman {kind}"), hparams, list(HPARAM_METRICS.get(kind, ()))


@contextlib.contextmanager
def open_run(
    kind: str,
    configs: Mapping[str, ConfigBase],
    *,
    name: str | None = None,
    runs_dir: str | Path | None = None,
    resume: bool = False,
    default_name: str | None = None,
    tensorboard: bool = True,
    describe: Mapping[str, Any] | None = None,
) -> Iterator[Run]:
    """Create (or, with ``resume``, reopen) a run directory and keep it open for the job.

    ``name``/``runs_dir`` default to the ``run`` config; ``default_name`` is the prefix of a generated name.
    Emissions are tracked when ``configs`` holds an ``emissions`` section with tracking enabled.
    """
    run_cfg = configs.get("run")
    name = name or (getattr(run_cfg, "name", None) if run_cfg else None)
    root = Path(runs_dir or (getattr(run_cfg, "runs_dir", None) if run_cfg else None) or "runs")
    if name is not None:
        check_run_name(name)
    if resume:
        if name is None:
            raise ColmanError("--resume needs the run to continue; pass --resume NAME or --name NAME")
        run_dir = root / name
        if not (run_dir / "config.json").is_file():
            raise ColmanError(f"cannot resume {run_dir}: no such run; check the name or --runs-dir")
    else:
        if name is None:
            name = generated_name(default_name or kind, root)
        run_dir = root / name
        if run_dir.exists() and any(run_dir.iterdir()):
            how = (
                "pass --resume to continue it, or choose another --name"
                if kind == "train"
                else ("choose another --name, or move it away if it is not needed")
            )  # only train has --resume (collect resumes by itself; see data/commands.py)
            raise RunExistsError(f"run {run_dir} already exists; {how}")
    run_dir.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        # one writer per run: a second --resume (or a job started under the same name meanwhile) is refused here,
        # before it removes the first one's temporary files or appends to its logs
        stack.enter_context(run_lock(run_dir, kind))
        if not resume and (run_dir / "config.json").exists():
            raise RunExistsError(f"run {run_dir} was just created by another colman process; choose another --name")
        if resume:
            # a job killed mid-write (kill -9, node failure) leaves its temporary file next to the intact target
            remove_stale_temps(run_dir)
            history = run_dir / "resumes.jsonl"
            row = {"time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"), "argv": sys.argv}
            with open(history, "ab", buffering=0) as fh:
                append_row(fh, history, (json.dumps(row) + "\n").encode("utf-8"))
        else:
            atomic_write_json(run_dir / "config.json", _describe(kind, configs, describe))
            git = git_description()
            if git is not None:
                atomic_write_text(run_dir / "git.txt", git)
        run = Run(dir=run_dir, kind=kind, configs=configs, resumed=resume)
        run.logger = MetricLogger(run_dir, tensorboard=tensorboard)
        stack.callback(run.logger.close)
        about = tensorboard_config(kind, configs)
        if tensorboard and not resume:  # a resumed run's TensorBoard has them already
            run.logger.describe(*about)
        tracker_name = getattr(configs.get("run"), "tracker", "none")
        if tracker_name != "none":  # closed with the logger
            run.logger.mirrors.append(make_tracker(tracker_name, run_dir, kind, about[1], resumed=resume))
        stack.enter_context(_sigterm_as_interrupt())
        em_cfg = configs.get("emissions")
        if em_cfg is not None and getattr(em_cfg, "emissions", False):
            stack.enter_context(track_emissions(run_dir, em_cfg, project_name=kind))
        yield run
