"""``colman study``: train, score and report a named set of runs (docs/study.md)."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import typer

from colman.errors import ConfigError

study_app = typer.Typer(
    help="A named study: a folder of configs plus study.toml; train every run, score it, write the report.",
    no_args_is_help=True,
)

_SPEC = typer.Argument(..., metavar="STUDY", help="Study folder holding study.toml (e.g. configs/study/heads).")
_OUT = typer.Option(None, "--out", metavar="DIR", help="Where the study's runs and report go (default: studies/NAME).")


def _load(spec_dir: Path, out: Path | None):  # type: ignore[no-untyped-def]
    from colman.study.runner import default_out  # start-up time: a command loads its library only when it runs
    from colman.study.spec import load_spec  # start-up time: a command loads its library only when it runs

    spec = load_spec(spec_dir)
    return spec, (out if out is not None else default_out(spec))


@study_app.command(
    "run",
    help="Do what is not done: the steps (collect, finetune-clip), every training run (resuming those that "
    "stopped), the evaluations of each final checkpoint, then write report.md / report.json. Run it again "
    "after an interruption to continue.",
)
def run(
    spec_dir: Path = _SPEC,
    out: Path | None = _OUT,
    only: str | None = typer.Option(
        None,
        "--only",
        metavar="RUN",
        help="Train and score only this run (all its seeds), or one seed's run (RUN-sSEED).",
    ),
    in_process: bool = typer.Option(
        False, "--in-process", help="Run each colman command in this process, not as a subprocess (tests, debugging)."
    ),
) -> None:
    from colman.cli.app import main  # cli.app imports this module to register the command: not at import time
    from colman.study.runner import run_study  # start-up time: a command loads its library only when it runs

    spec, target = _load(spec_dir, out)
    # (in this process, each command leaves saying how to continue to the study, as a subprocess of it does)
    report = run_study(spec, target, echo=lambda line: typer.echo(line, err=True), only=only,
                       in_process=partial(main, part_of_job=True) if in_process else None)  # fmt: skip
    typer.echo(f"report: {report}")


@study_app.command("status", help="What is done, partly done and still to do, from the study's folder.")
def status(spec_dir: Path = _SPEC, out: Path | None = _OUT) -> None:
    from colman.study.state import plan, time_left  # start-up time: a command loads its library only when it runs

    spec, target = _load(spec_dir, out)
    items = plan(spec, target)
    width = max(len(i.name) for i in items)
    for i in items:
        typer.echo(f"{i.state:8} {i.kind:6} {i.name:{width}}  {i.detail}")
    done = sum(i.state == "done" for i in items)
    report = target / "report.md"
    typer.echo(f"{done} of {len(items)} done; report: {report if report.is_file() else 'not written yet'}")
    left = time_left(spec, target) if done < len(items) else None
    if left is not None:
        typer.echo(f"study: {left}")


@study_app.command("report", help="Write report.md / report.json from what is done so far (runs nothing).")
def report(spec_dir: Path = _SPEC, out: Path | None = _OUT) -> None:
    from colman.study.report import write_report  # start-up time: a command loads its library only when it runs

    spec, target = _load(spec_dir, out)
    if not target.is_dir():
        raise ConfigError(f"no study folder {target}; run colman study run {spec_dir} first (or pass --out)")
    typer.echo(f"report: {write_report(spec, target)}")


def register(app: typer.Typer) -> None:
    app.add_typer(study_app, name="study")
