"""``colman finetune-clip``: supervised CLIP fine-tuning on a collected dataset."""

from __future__ import annotations

import typer

from colman.cli.options import Configs, config_command
from colman.config.settings import FinetuneSettings

SECTIONS = FinetuneSettings.classes()


def register(app: typer.Typer) -> None:
    @config_command(
        app,
        "finetune-clip",
        SECTIONS,
        help="Fine-tune a CLIP encoder on a collected dataset: softmax over the 50 class prompts against the "
        "visible-pixel soft target; frozen trunk cached; best checkpoint by val loss.",
    )
    def finetune_clip(configs: Configs) -> None:
        from colman.finetune.clip import run_finetune  # start-up time: a command loads its library only when it runs

        run_finetune(FinetuneSettings.from_configs(configs))
