"""``colman scene``: look at the embedded rooms."""

from __future__ import annotations

import typer

from colman.errors import NotBuiltError

scene_app = typer.Typer(help="Inspect scenes: top-down maps and sample views.", no_args_is_help=True)


@scene_app.command("show", help="Top-down map and sample views of a scene. Not built yet.")
def show() -> None:
    raise NotBuiltError("colman scene show is not built yet (see the recordings issue)")


def register(app: typer.Typer) -> None:
    app.add_typer(scene_app, name="scene")
