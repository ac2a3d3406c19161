"""What ``colman eval`` does besides scoring an agent: ``--checkpoint``, ``--export-policy``, ``--compare RUN ...``
and ``--plot DIR`` (``colman/cli/evaluate.py`` declares the options and calls :func:`checkpoint_or_compare`):

- ``colman eval --checkpoint PATH [--split val|test]``: score a training checkpoint with the evaluator;
- ``colman eval --compare RUN1 RUN2 ...``: the runs side by side (Tables I/II layout);
- ``colman eval --compare RUN1 RUN2 ... --plot DIR``: also Figures 5-7 as PNG in DIR.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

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


def checkpoint_or_compare(
    settings: EvalSettings,
    runs: list[str] | None,
    compare: bool,
    plot: Path | None,
    given: Mapping[str, set[str]] | None = None,
    export_policy: Path | None = None,
) -> EvalSettings | None:
    """Handle --compare/--plot (returns None: done) or prepare a --checkpoint evaluation (returns its settings)."""
    if runs and not compare:
        raise ConfigError(f"unexpected argument {runs[0]!r}; to compare runs pass --compare RUN1 RUN2 ...")
    if plot is not None and not compare:
        raise ConfigError("--plot draws the figures of compared runs; pass --compare RUN1 RUN2 ... --plot DIR")
    if compare:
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
        return None
    ev = settings.eval
    if not ev.checkpoint:
        if export_policy is not None:
            raise ConfigError("--export-policy needs --checkpoint PATH|RUN (the checkpoint to export)")
        return settings  # expert / random: do not pay for importing torch and the models
    named = Path(settings.run.runs_dir) / str(ev.checkpoint)
    if not Path(str(ev.checkpoint)).exists() and (named / "checkpoints").is_dir():  # a run's name: its last.pt
        settings = settings.replace(eval=ev.replace(checkpoint=str(named / "checkpoints" / "last.pt")))
    if export_policy is not None:
        from colman.rl.checkpoint import export_eval_checkpoint  # start-up time: torch loads only to export

        if export_policy.is_dir():
            raise ConfigError(f"--export-policy {export_policy} is a folder; give a file name such as policy.pt")
        if export_policy.exists():
            raise ConfigError(f"--export-policy {export_policy} exists; colman does not overwrite it: give a new name")
        checkpoint = str(settings.eval.checkpoint)
        out = export_eval_checkpoint(checkpoint, export_policy)
        print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB): the policy of {checkpoint} for eval")
        return None
    # start-up time: torch and the models load only for --checkpoint
    from colman.evaluation.checkpoint_agent import prepare_checkpoint_eval

    return prepare_checkpoint_eval(settings, given)
