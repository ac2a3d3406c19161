"""``colman eval``: score an agent on the fixed evaluation episodes."""

from __future__ import annotations

import inspect
from pathlib import Path

import typer

from colman.cli.options import Configs, Given, config_command
from colman.config.settings import EvalSettings

SECTIONS = EvalSettings.classes()

#: The options beside the config sections: RUN ... with --compare, --plot DIR, --export-policy FILE.
EVAL_EXTRA = [
    inspect.Parameter(
        "runs",
        inspect.Parameter.POSITIONAL_OR_KEYWORD,
        default=typer.Argument(None, metavar="RUN", help="Runs (names in --runs-dir, or paths) for --compare."),
        annotation=list[str] | None,
    ),
    inspect.Parameter(
        "compare",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(False, "--compare", help="Put the RUNs side by side (eval results, or train/val means)."),
        annotation=bool,
    ),
    inspect.Parameter(
        "plot",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(
            None, "--plot", metavar="DIR", help="With --compare: draw the paper's Figures 5-7 of the RUNs into DIR."
        ),
        annotation=Path | None,
    ),
    inspect.Parameter(
        "export_policy",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(
            None,
            "--export-policy",
            metavar="FILE",
            help="With --checkpoint: write it to FILE without the optimiser and RNG states (an evaluation-only "
            "checkpoint, a quarter of the size) and exit.",
        ),
        annotation=Path | None,
    ),
]


def register(app: typer.Typer) -> None:
    # TaskConfig.scenes (the training scenes) stays off this command: --scenes here is EvalConfig.only_scenes.
    @config_command(
        app,
        "eval",
        SECTIONS,
        help="Score an agent (expert, random or a checkpoint) on the fixed val/test episodes: rich table, results "
        "JSON/CSV and per-episode JSONL in the run directory.",
        hidden_fields=("scenes",),
        extra=EVAL_EXTRA,
        common=("checkpoint", "agent", "split", "scenes", "episodes", "workers", "name", "runs_dir"),
    )
    def evaluate(
        configs: Configs,
        runs: list[str] | None = None,
        compare: bool = False,
        plot: Path | None = None,
        export_policy: Path | None = None,
        given: Given | None = None,
    ) -> None:
        # start-up time: a command loads its library only when it runs
        from colman.evaluation.command import eval_command

        eval_command(EvalSettings.from_configs(configs), runs, compare, plot, given, export_policy)
