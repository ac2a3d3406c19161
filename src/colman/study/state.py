"""What a study has done, read from its folder, never from a separate state file that could disagree with it.

- a step: its ``done/<name>.json`` marker, written after its command exited 0;
- a training run (a ``[[run]]`` entry, or with ``seeds`` one per seed, ``runs/<run>-s<seed>``): a checkpoint ``ep<N>.pt`` with N >= the budget is done, one short of it is partial (it resumes); a
  run that a live job writes (its run lock names the process, :mod:`colman.tracking.lock`) is running, counted by
  the rows that job has logged; a run folder without a checkpoint and without a live job is to do again;
- an evaluation: ``results.json`` in ``runs/<run>-<split>-ep<N>`` (N: the scored checkpoint; with ``[eval]
  targets`` one per target-class split, ``runs/<run>-<split>-<seen|unseen>-ep<N>``).

And how long the rest takes (:func:`time_left`): the training episodes left at the rate its runs' jobs measured
(their ``metrics.jsonl``: from a job's start row to its last train row), the evaluations left at the seconds its
evaluations took (``commands.jsonl``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from colman.study.spec import StudySpec
from colman.tablefit import duration
from colman.tracking.lock import RUN_LOCK, Holder, live_holder
from colman.tracking.logger import read_metrics

#: Seconds of training a job must have logged before its rate is said.
MIN_RATE_SECONDS = 5.0


@dataclasses.dataclass(frozen=True)
class Item:
    """One piece of work of a study."""

    kind: str  # step | train | eval
    name: str  # the run directory's name in OUT/runs
    state: str  # done | running | partial | todo
    detail: str  # what the state means (episodes trained, ...)
    run: str = ""  # the training run an evaluation scores
    split: str = ""  # the evaluation's split
    targets: str = ""  # the evaluation's target-class split (seen, unseen; "": the run's own targets)


@dataclasses.dataclass(frozen=True)
class Job:
    """One training job of a run, as its log says: the episodes it took the run from and to, in how many seconds."""

    start: int
    end: int
    seconds: float


@dataclasses.dataclass(frozen=True)
class Training:
    """A training run's state: its last checkpoint, the job training it now (None: none) and the jobs it had."""

    checkpointed: int
    holder: Holder | None
    jobs: tuple[Job, ...]

    @property
    def episodes(self) -> int:
        """Its episodes: the checkpoint's, or what the job training it now has logged beyond it."""
        logged = self.jobs[-1].end if self.jobs and self.holder is not None else 0
        return max(self.checkpointed, logged)


def _episodes_of(path: Path) -> int:
    try:
        return int(path.stem[2:])
    except ValueError:
        return -1


def final_checkpoint(out: Path, run: str) -> tuple[int, Path | None]:
    """(episodes, file) of the run's latest numbered checkpoint; (0, None) when it has none."""
    folder = out / "runs" / run / "checkpoints"
    best = max((p for p in folder.glob("ep*.pt")), key=_episodes_of, default=None) if folder.is_dir() else None
    return (_episodes_of(best), best) if best is not None else (0, None)


def jobs(run_dir: Path) -> tuple[Job, ...]:
    """The training jobs in a run's log: from each start or resume row to the last train row after it."""
    found: list[list[float]] = []
    for row in read_metrics(run_dir):
        if row.get("event") in ("start", "resume"):
            found.append([row["step"], row["step"], row["time"], row["time"]])
        elif "window" in row and found:
            found[-1][1], found[-1][3] = row["step"], row["time"]
    return tuple(Job(int(a), int(b), t1 - t0) for a, b, t0, t1 in found)


def training(out: Path, run: str) -> Training:
    run_dir = out / "runs" / run
    return Training(final_checkpoint(out, run)[0], live_holder(run_dir / RUN_LOCK), jobs(run_dir))


def rate(measured: tuple[Job, ...] | list[Job]) -> float | None:
    """Episodes per second over these jobs; None before :data:`MIN_RATE_SECONDS` of them."""
    seconds = sum(j.seconds for j in measured)
    return sum(j.end - j.start for j in measured) / seconds if seconds >= MIN_RATE_SECONDS else None


def _per_s(r: float) -> str:
    return f"{r:.2f} episodes/s" if r < 1 else f"{r:.1f} episodes/s"


def target_splits(spec: StudySpec) -> tuple[str, ...]:
    """The target-class splits each scene split is scored on: ``[eval] targets``, or ("",): the run's own."""
    return spec.eval.targets or ("",)


def eval_name(run: str, split: str, targets: str, episodes: int | None) -> str:
    """``<run>-<split>[-<targets>]-ep<N>``: the evaluation of checkpoint ``ep<N>.pt`` (N None: not trained yet)."""
    base = f"{run}-{split}" + (f"-{targets}" if targets else "")
    return base if episodes is None else f"{base}-ep{episodes}"


def slot_label(split: str, targets: str) -> str:
    """How the status and the report name an evaluation's episodes: ``val``, or ``val, unseen classes``."""
    return f"{split}, {targets} classes" if targets else split


def baseline_name(agent: str, split: str, targets: str = "") -> str:
    return f"baseline-{agent}-{split}" + (f"-{targets}" if targets else "")


def _train_item(spec: StudySpec, name: str, t: Training) -> Item:
    budget = spec.episodes
    if t.checkpointed >= budget:
        return Item("train", name, "done", f"{t.checkpointed} episodes")
    if t.holder is not None:
        detail = f"{t.episodes} of {budget} episodes, training now (pid {t.holder.pid})"
        now = rate(t.jobs[-1:])
        if now is not None:
            detail += f": {_per_s(now)}, {duration((budget - t.episodes) / now)} left"
        return Item("train", name, "running", detail)
    if t.checkpointed > 0:
        return Item("train", name, "partial", f"{t.checkpointed} of {budget} episodes")
    return Item("train", name, "todo", f"0 of {budget} episodes")


def plan(spec: StudySpec, out: Path) -> list[Item]:
    """Every step, run and evaluation of the study with its state, in the order they run."""
    items = []
    for step in spec.steps:
        done = (out / "done" / f"{step.name}.json").is_file()
        started = (out / "runs" / step.name).exists()
        items.append(Item("step", step.name, "done" if done else "partial" if started else "todo",
                          step.command if done else f"{step.command}, not finished" if started else step.command))  # fmt: skip
    for unit in spec.units():
        t = training(out, unit.name)
        episodes = t.checkpointed
        items.append(_train_item(spec, unit.name, t))
        for split in spec.eval.splits:
            for targets in target_splits(spec):
                name = eval_name(unit.name, split, targets, episodes if episodes >= spec.episodes else None)
                has = (out / "runs" / name / "results.json").is_file()
                state = "done" if has and episodes >= spec.episodes else "todo"
                items.append(Item("eval", name, state, f"{slot_label(split, targets)}, {spec.eval.episodes} episodes "
                                  "per scene", unit.name, split, targets))  # fmt: skip
    for agent in spec.eval.baselines:
        for split in spec.eval.splits:
            for targets in target_splits(spec):
                name = baseline_name(agent, split, targets)
                state = "done" if (out / "runs" / name / "results.json").is_file() else "todo"
                items.append(Item("eval", name, state, f"{agent} agent, {slot_label(split, targets)}", agent, split,
                                  targets))  # fmt: skip
    return items


def _eval_seconds(out: Path) -> float | None:
    """The mean seconds of the study's evaluations so far (``commands.jsonl``), None before the first."""
    path = out / "commands.jsonl"
    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()] if path.is_file() else []
    took = [r["seconds"] for r in rows if r.get("args", [""])[0] == "eval" and r.get("rc") == 0]
    return sum(took) / len(took) if took else None


def time_left(spec: StudySpec, out: Path) -> str | None:
    """'about 1 h 20 min left: 5400 training episodes at 1.3 episodes/s (...) and 6 evaluations (...)', or None
    while nothing has been measured."""
    runs = {u.name: training(out, u.name) for u in spec.units()}
    train = sum(max(spec.episodes - t.episodes, 0) for t in runs.values())
    items = plan(spec, out)
    evals = sum(i.kind == "eval" and i.state != "done" for i in items)
    steps = sum(i.kind == "step" and i.state != "done" for i in items)
    per_episode = rate([j for t in runs.values() for j in t.jobs])
    per_eval = _eval_seconds(out)
    if (train and per_episode is None) or (not train and (not evals or per_eval is None)):
        return None
    seconds, parts = 0.0, []
    if train and per_episode is not None:
        seconds += train / per_episode
        parts.append(f"{train} training episodes at {_per_s(per_episode)} (measured on its runs so far)")
    if evals:
        seconds += evals * (per_eval or 0.0)
        each = f"about {duration(per_eval)} each" if per_eval is not None else "not measured yet"
        parts.append(f"{evals} evaluation{'s' if evals > 1 else ''} ({each})")
    after = f", after its {steps} unfinished step{'s' if steps > 1 else ''}" if steps else ""
    return f"about {duration(seconds)} left{after}: " + " and ".join(parts)
