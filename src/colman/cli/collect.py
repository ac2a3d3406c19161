"""``colman collect``: labelled egocentric frames for CLIP fine-tuning (and ``--verify DIR``)."""

from __future__ import annotations

import inspect
from pathlib import Path

import typer

from colman.cli.options import Configs, config_command
from colman.config.settings import CollectSettings

SECTIONS = CollectSettings.classes()

VERIFY = inspect.Parameter(
    "verify",
    inspect.Parameter.KEYWORD_ONLY,
    default=typer.Option(None, "--verify", help="Check the integrity of dataset DIR (every shard's sha256) and exit."),
    annotation=Path | None,
)


def register(app: typer.Typer) -> None:
    @config_command(
        app,
        "collect",
        SECTIONS,
        help="Collect labelled egocentric frames (the CLIP dataset): one agent turns 12 x 30 degrees at sampled "
        "positions while the other stands still; resumable; --verify DIR checks a dataset.",
        extra=[VERIFY],
        hidden_fields=("size", "rotate_step"),  # set by collect's --size and --turns
    )
    def collect(configs: Configs, verify: Path | None) -> None:
        # start-up time: a command loads its library only when it runs
        from colman.data.commands import run_collection, verify_command

        if verify is not None:
            verify_command(verify)
        else:
            run_collection(CollectSettings.from_configs(configs))
