"""``colman train``: A3C with a DAgger warm start."""

from __future__ import annotations

import typer

from colman.cli.options import Configs, config_command
from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.errors import NotBuiltError

SECTIONS = (RunConfig, SimConfig, TaskConfig, ModelConfig, A3CConfig, DaggerConfig, EmissionsConfig)


def register(app: typer.Typer) -> None:
    @config_command(
        app, "train", SECTIONS, help="Train a FurnLift policy with A3C and a DAgger warm start. Not built yet."
    )
    def train(configs: Configs) -> None:
        raise NotBuiltError("colman train is not built yet (see the training issue); nothing was written")
