"""The ``colman`` command: a thin typer layer over the library.

Each subcommand lives in its own module, parses its options into typed configs and calls one library
function. Errors a user can fix (:class:`~colman.errors.ColmanError`) print as one line and exit 2;
``--debug`` (or ``COLMAN_DEBUG=1``) shows the traceback instead.
"""

from __future__ import annotations

import importlib
import os
import shlex
import sys

import typer

import colman
from colman import threads
from colman.cli import collect, emissions, evaluate, finetune, hpc, scene, streams, study, train
from colman.errors import ColmanError, StoppedError
from colman.processes import join_parent_job
from colman.tracking.atomic import NO_SPACE, disk_full

app = typer.Typer(
    name="colman",
    help="Collaborative multi-agent visual navigation (FurnLift): collect, finetune-clip, train, eval, emissions, "
    "hpc-pack, hpc-prefetch, scene, study.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"colman {colman.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks instead of one-line errors."),
) -> None:
    """colman: two agents find a television and lift it together."""


def _register() -> None:
    for module in (collect, finetune, train, evaluate, emissions, hpc, scene, study):
        module.register(app)


_register()


def _exception_classes(name: str) -> tuple[type[BaseException], ...]:
    """``name`` from typer's vendored click (typer >= 0.29) and from click itself, whichever exist."""
    found: list[type[BaseException]] = []
    for module in ("typer._click.exceptions", "typer.exceptions", "click.exceptions"):
        try:
            cls = getattr(importlib.import_module(module), name, None)
        except ImportError:
            continue
        if isinstance(cls, type) and cls not in found:
            found.append(cls)
    return tuple(found)


_EXIT = _exception_classes("Exit")
_ABORT = _exception_classes("Abort")
_USAGE = _exception_classes("UsageError")
_CLICK = _exception_classes("ClickException")


_INTERRUPTED = "interrupted: what was written so far is kept"
#: How each long job continues after an interruption (the commands' own pages say more).
_CONTINUE = {
    # (a run of this process says its own name: colman.rl.session raises StoppedError with it)
    "train": "if its run had started, continue it with colman train --resume NAME (the run's name)",
    "collect": "run the same collect command again to continue the dataset",
    "finetune-clip": "the best epoch so far (if one finished) is in the run's clip_best.pt; finetune-clip has no "
    "resume (start again, or from it with --pretrained)",
    "eval": "eval has no resume: run it again",
    "study": "continue with the same command: colman {command} (finished runs are kept, stopped ones resume)",
}


#: The commands that run jobs (and write run directories), for which a dropped standard output is worth a note.
_JOBS = frozenset({"collect", "finetune-clip", "train", "eval", "hpc-pack", "hpc-prefetch", "study"})


def _command(args: list[str]) -> str:
    return next((a for a in args if not a.startswith("-")), "")


def _interrupted_line(args: list[str]) -> str:
    command = _command(args)
    if command == "hpc-pack":  # it writes its bundle in a staging folder that an interrupt removes
        return "interrupted: the unfinished bundle was removed; nothing was written"
    if command == "study" and "run" not in args:  # study status / report: nothing to continue
        return _INTERRUPTED
    how = _CONTINUE.get(command, "").format(command=shlex.join(args))
    return f"{_INTERRUPTED}; {how}" if how else _INTERRUPTED


def _usage_line(e: BaseException) -> str:
    ctx = getattr(e, "ctx", None)
    where = ctx.command_path if ctx is not None else "colman"
    message = e.format_message() if hasattr(e, "format_message") else str(e)
    return f"error: {message.rstrip('.')}; see '{where} --help'"


def _debug_requested(argv: list[str]) -> bool:
    return "--debug" in argv or os.environ.get("COLMAN_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None, *, part_of_job: bool = False) -> int:
    """Console entry point; returns (and exits with) the status code.

    ``part_of_job``: this command is a part of another colman job (``colman study run``), which says how to
    continue after an interrupt: this one says nothing of it (a subprocess of such a job: :data:`colman.processes.PARENT_ENV`).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if argv is None:  # the console script, before torch or numpy is imported: colman sizes its thread pools itself
        threads.pin_environment(1)
        part_of_job = join_parent_job()  # a command of a study dies with the study
    debug = _debug_requested(args)

    def interrupted(line: str) -> None:
        if not part_of_job:
            typer.echo(line, err=True)

    if argv is None:  # the console script: a reader of its output that goes away must not stop the job
        streams.guard()
    try:
        rv = app(args=args, prog_name="colman", standalone_mode=False)
        # Outside standalone mode typer returns the exit code of a typer.Exit, and turns Ctrl-C / SIGTERM
        # (KeyboardInterrupt) into Exit(130) before we could catch it.
        code = rv if isinstance(rv, int) and not isinstance(rv, bool) else 0
        if code == 130:
            interrupted(_interrupted_line(args))
    except StoppedError as e:  # an interrupted job that says how it continues (the run it names)
        interrupted(f"{_INTERRUPTED}; {e}")
        code = e.exit_code
    except ColmanError as e:
        if debug:
            raise
        typer.echo(f"error: {e}", err=True)
        code = e.exit_code
    except _EXIT as e:
        code = getattr(e, "exit_code", 0)
    except _USAGE as e:
        if "NoArgsIsHelp" in type(e).__name__:
            code = 0  # a bare group ("colman", "colman emissions"): typer has printed its help
        else:
            typer.echo(_usage_line(e), err=True)
            code = 2
    except _CLICK as e:
        e.show()
        code = getattr(e, "exit_code", 1)
    except (KeyboardInterrupt, *_ABORT):
        interrupted(_interrupted_line(args))
        code = 130
    except Exception as e:  # an internal error: still one line unless --debug
        if debug:
            raise
        full = _disk_full(e)
        if full is not None:  # a write outside colman's own writers (TensorBoard, a library) found the disk full
            typer.echo(f"error: {full}", err=True)
            return _finish(args, argv, full.exit_code)
        typer.echo(
            f"internal error: {type(e).__name__}: {e} (run again with --debug for the traceback and report it)",
            err=True,
        )
        code = 1
    return _finish(args, argv, code)


def _finish(args: list[str], argv: list[str] | None, code: int) -> int:
    if argv is None:
        if _command(args) in _JOBS and not {"-h", "--help"} & set(args):  # (`colman train --help | head`: no note)
            streams.closed_note(finished=code == 0)
        sys.exit(code)
    return code


def _disk_full(e: BaseException) -> ColmanError | None:
    """The one-line error for an ENOSPC / EDQUOT that reached the top (the user's disk is full, not a bug)."""
    seen: set[int] = set()
    while e is not None and id(e) not in seen:  # it may be wrapped (a writer thread's error re-raised)
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in NO_SPACE:
            return disk_full(e.filename if isinstance(e.filename, str) else None, None)
        e = e.__cause__ or e.__context__  # type: ignore[assignment]
    return None


if __name__ == "__main__":
    main()
