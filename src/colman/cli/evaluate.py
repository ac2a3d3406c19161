"""``colman eval``: score an agent on the fixed evaluation episodes."""

from __future__ import annotations

from pathlib import Path

import typer

from colman.cli.options import Configs, Given, config_command
from colman.config.settings import EvalSettings
from colman.rl.eval_cli import EVAL_EXTRA  # --checkpoint, --compare RUN..., --plot DIR

SECTIONS = EvalSettings.classes()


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
        from colman.evaluation.runner import run_evaluation

        # start-up time: a command loads its library only when it runs
        from colman.rl.eval_cli import checkpoint_or_compare

        settings = EvalSettings.from_configs(configs)
        scored = checkpoint_or_compare(settings, runs, compare, plot, given, export_policy)  # --checkpoint, --compare
        if scored is not None:
            run_evaluation(scored)
