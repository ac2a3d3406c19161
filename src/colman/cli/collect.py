"""``colman collect``: labelled egocentric frames for CLIP fine-tuning."""

from __future__ import annotations

import typer

from colman.errors import NotBuiltError


def register(app: typer.Typer) -> None:
    @app.command("collect", help="Collect labelled egocentric frames (the CLIP dataset). Not built yet.")
    def collect() -> None:
        raise NotBuiltError("colman collect is not built yet (see the collect/finetune issue); nothing was written")
