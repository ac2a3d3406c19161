"""``colman scene show``: look at a scene (top-down map and sample views)."""

from __future__ import annotations

import inspect
from pathlib import Path

import typer

from colman.cli.options import Configs, config_command
from colman.config import SimConfig

scene_app = typer.Typer(help="Inspect scenes: top-down maps and sample views.", no_args_is_help=True)

EXTRA = [
    inspect.Parameter(
        "scene",
        inspect.Parameter.POSITIONAL_OR_KEYWORD,
        default=typer.Argument(..., metavar="SCENE", help="Scene name, e.g. FloorPlan226 (embedded: 201-230)."),
        annotation=str,
    ),
    inspect.Parameter(
        "out",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(None, "--out", "-o", metavar="PNG", help="Picture to write (default: ./SCENE.png)."),
        annotation=Path | None,
    ),
    inspect.Parameter(
        "views",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(4, "--views", help="Sample views beside the map, 0-12 (the first faces the TV)."),
        annotation=int,
    ),
    inspect.Parameter(
        "view_size",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(224, "--view-size", help="Width and height in pixels of each view, 32-1024."),
        annotation=int,
    ),
]


def register(app: typer.Typer) -> None:
    # --size and --agents are set by the command itself (views at --view-size, one agent looking).
    @config_command(
        scene_app,
        "show",
        (SimConfig,),
        help="Top-down map (walls, furniture, the TV, reachable cells) and sample views of a scene, as one PNG.",
        extra=EXTRA,
        hidden_fields=("size", "agents"),
    )
    def show(configs: Configs, scene: str, out: Path | None = None, views: int = 4, view_size: int = 224) -> None:
        # start-up time: a command loads its library only when it runs
        from colman.evaluation.scene_show import show_scene

        sim = configs["sim"]
        assert isinstance(sim, SimConfig)  # the command's one section
        info = show_scene(scene, sim, out=out, views=views, view_size=view_size)
        typer.echo(f"wrote {info['out']} ({info['size'][0]}x{info['size'][1]}): {info['title']}")

    app.add_typer(scene_app, name="scene")
