"""``colman eval``: score an agent on the fixed evaluation episodes."""

from __future__ import annotations

import typer

from colman.cli.options import Configs, config_command
from colman.config import EmissionsConfig, RunConfig, SimConfig, TaskConfig
from colman.config.eval import EvalConfig

SECTIONS = (RunConfig, SimConfig, TaskConfig, EvalConfig, EmissionsConfig)


def register(app: typer.Typer) -> None:
    # TaskConfig.scenes (the training scenes) stays off this command: --scenes here is EvalConfig.only_scenes.
    @config_command(
        app,
        "eval",
        SECTIONS,
        help="Score an agent (expert, random or a checkpoint) on the fixed val/test episodes: rich table, results "
        "JSON/CSV and per-episode JSONL in the run directory.",
        hidden_fields=("scenes",),
    )
    def evaluate(configs: Configs) -> None:
        from colman.evaluation.runner import run_evaluation

        run_evaluation(configs)
