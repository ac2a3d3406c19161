"""``colman hpc-pack``: container definition, prefetch and SLURM job scripts."""

from __future__ import annotations

import typer

from colman.errors import NotBuiltError


def register(app: typer.Typer) -> None:
    @app.command("hpc-pack", help="Write an Apptainer/SLURM bundle for a cluster. Not built yet.")
    def hpc_pack() -> None:
        raise NotBuiltError("colman hpc-pack is not built yet (see the hpc-pack issue); nothing was written")
