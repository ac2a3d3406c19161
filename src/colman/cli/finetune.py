"""``colman finetune-clip``: supervised CLIP fine-tuning on a collected dataset."""

from __future__ import annotations

import typer

from colman.errors import NotBuiltError


def register(app: typer.Typer) -> None:
    @app.command("finetune-clip", help="Fine-tune a CLIP encoder on a collected dataset. Not built yet.")
    def finetune_clip() -> None:
        raise NotBuiltError(
            "colman finetune-clip is not built yet (see the collect/finetune issue); nothing was written"
        )
