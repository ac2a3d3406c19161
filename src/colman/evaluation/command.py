"""``colman eval`` as one library call, :func:`eval_command` (``colman/cli/evaluate.py`` declares the options):

- ``colman eval [--agent expert|random|module:factory]``: score an agent (:mod:`colman.evaluation.runner`);
- ``colman eval --checkpoint PATH|RUN [--split val|test]``: score a training checkpoint with the evaluator (the
  file is read once, its model built once);
- ``colman eval --checkpoint PATH|RUN --export-policy FILE``: its policy without the optimiser and RNG states;
- ``colman eval --compare RUN1 RUN2 ...``: the runs side by side (Tables I/II layout);
- ``colman eval --compare RUN1 RUN2 ... --plot DIR``: also Figures 5-7 as PNG in DIR.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rich.console import Console

from colman.config.core import ConfigBase
from colman.config.settings import EvalSettings
from colman.errors import ConfigError
from colman.evaluation.compare import compare_runs, compare_table, resolve_run
from colman.evaluation.plots import plot_figures


def _options_set(
    configs: Mapping[str, ConfigBase],
    given: Mapping[str, set[str]] | None,
    keep: set[tuple[str, str]],
    keep_sections: frozenset[str] = frozenset(),
) -> list[str]:
    """The options (as typed: ``--record``) the user set, other than ``keep`` = {(section, field)} and the
    ``keep_sections`` (``--no-emissions`` is harmless anywhere)."""
    out = []
    for section, fields in sorted((given or {}).items()):
        cfg = configs.get(section)
        if cfg is None or section in keep_sections:
            continue
        names = {f.name: f.metadata.get("cli") or f.name for f in dataclasses.fields(cfg)}
        out += [f"--{names.get(f, f).replace('_', '-')}" for f in sorted(fields) if (section, f) not in keep]
    return out


def eval_command(
    settings: EvalSettings,
    runs: list[str] | None = None,
    compare: bool = False,
    plot: Path | None = None,
    given: Mapping[str, set[str]] | None = None,
    export_policy: Path | None = None,
) -> dict[str, Any] | None:
    """``colman eval``: compare runs (--compare, --plot), export a checkpoint's policy (--export-policy), or score
    the agent (a --checkpoint is read once and its model built once) and return
    :func:`~colman.evaluation.runner.run_evaluation`'s result; None when nothing was scored."""
    if runs and not compare:
        raise ConfigError(f"unexpected argument {runs[0]!r}; to compare runs pass --compare RUN1 RUN2 ...")
    if plot is not None and not compare:
        raise ConfigError("--plot draws the figures of compared runs; pass --compare RUN1 RUN2 ... --plot DIR")
    if compare:
        _compare(settings, runs, plot, given)
        return None
    from colman.evaluation.runner import run_evaluation  # start-up time: --compare needs neither torch nor the sim

    ev = settings.eval
    if not ev.checkpoint:
        if export_policy is not None:
            raise ConfigError("--export-policy needs --checkpoint PATH|RUN (the checkpoint to export)")
        return run_evaluation(settings)  # expert / random: do not pay for importing torch and the models
    named = Path(settings.run.runs_dir) / str(ev.checkpoint)
    if not Path(str(ev.checkpoint)).exists() and (named / "checkpoints").is_dir():  # a run's name: its last.pt
        settings = settings.replace(eval=ev.replace(checkpoint=str(named / "checkpoints" / "last.pt")))
    if export_policy is not None:
        _export(str(settings.eval.checkpoint), export_policy)
        return None
    # start-up time: torch and the models load only for --checkpoint
    from colman.evaluation.checkpoint_agent import prepare_checkpoint_eval

    settings, agent = prepare_checkpoint_eval(settings, given)
    return run_evaluation(settings, agent=agent)


def _compare(
    settings: EvalSettings, runs: list[str] | None, plot: Path | None, given: Mapping[str, set[str]] | None
) -> None:
    """--compare RUN1 RUN2 ...: the runs' table; with --plot DIR, Figures 5-7 too."""
    if not runs:
        raise ConfigError("--compare needs at least one run: colman eval --compare RUN1 RUN2 ...")
    ignored = _options_set(settings, given, keep={("run", "runs_dir")}, keep_sections=frozenset({"emissions"}))
    if ignored:
        raise ConfigError(
            f"--compare only reads finished runs (with --runs-dir and --plot); drop {', '.join(ignored)}, or "
            "run the evaluation first and compare its run"
        )
    if plot is not None and plot.exists() and not plot.is_dir():
        raise ConfigError(f"--plot {plot} is a file; give a folder for fig5.png, fig6.png and fig7.png")
    runs_dir = settings.run.runs_dir
    console = Console()
    console.print(compare_table(compare_runs(runs, runs_dir), console.width))
    if plot is not None:
        paths = plot_figures([resolve_run(r, runs_dir) for r in runs], plot)
        console.print("figures: " + ", ".join(str(p) for p in paths))


def _export(checkpoint: str, export_policy: Path) -> None:
    """--export-policy FILE: the checkpoint without its optimiser and RNG states."""
    from colman.rl.checkpoint import export_eval_checkpoint  # start-up time: torch loads only to export

    if export_policy.is_dir():
        raise ConfigError(f"--export-policy {export_policy} is a folder; give a file name such as policy.pt")
    if export_policy.exists():
        raise ConfigError(f"--export-policy {export_policy} exists; colman does not overwrite it: give a new name")
    out = export_eval_checkpoint(checkpoint, export_policy)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB): the policy of {checkpoint} for eval")
