"""``colman eval``: score an agent on the fixed evaluation episodes."""

from __future__ import annotations

import typer

from colman.errors import NotBuiltError


def register(app: typer.Typer) -> None:
    @app.command("eval", help="Evaluate an agent (expert, random or a checkpoint) on fixed episodes. Not built yet.")
    def evaluate() -> None:
        raise NotBuiltError("colman eval is not built yet (see the FurnLift task issue); nothing was written")
