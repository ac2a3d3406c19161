"""``colman hpc-pack`` (write the cluster bundle) and ``colman hpc-prefetch`` (what its prefetch.sh runs)."""

from __future__ import annotations

from pathlib import Path

import typer

from colman.cli.options import Configs, config_command
from colman.config.hpc import HpcConfig


def register(app: typer.Typer) -> None:
    @config_command(
        app,
        "hpc-pack",
        (HpcConfig,),
        help="Write an Apptainer/SLURM bundle for a cluster: container "
        "definition with a colman wheel, prefetch script, SLURM job scripts, copy script, README.",
    )
    def hpc_pack(configs: Configs) -> None:
        from colman.hpc.pack import write_bundle  # start-up time: a command loads its library only when it runs

        hpc = configs["hpc"]
        assert isinstance(hpc, HpcConfig)  # the command's one section
        bundle = write_bundle(hpc)
        typer.echo(f"wrote {bundle.dir} ({len(bundle.files)} files) and {bundle.tarball}")
        typer.echo(f"next: see {bundle.dir / 'README.md'} (build colman.sif, ./prefetch.sh, ./copy.sh, sbatch)")

    @app.command(
        "hpc-prefetch",
        help="Cache the AI2-THOR build and open_clip weights for offline cluster jobs "
        "(run where there is internet; the bundle's prefetch.sh calls it).",
    )
    def hpc_prefetch(
        cache: Path = typer.Option(..., "--cache", help="Cache folder (the bundle's cache/)."),
        clip: list[str] = typer.Option(
            ["ViT-B-32:openai"], "--clip", help="open_clip weights MODEL:TAG (repeat the option for several)."
        ),
        ai2thor_platform: str = typer.Option(
            "CloudRendering", "--ai2thor-platform", help="AI2-THOR build: CloudRendering or Linux64."
        ),
        ai2thor_commit: str | None = typer.Option(
            None, "--ai2thor-commit", help="AI2-THOR build commit (default: the one the installed ai2thor pins)."
        ),
        ai2thor: bool = typer.Option(True, "--ai2thor/--no-ai2thor", help="Fetch the AI2-THOR build."),
    ) -> None:
        from colman.hpc.prefetch import prefetch  # start-up time: a command loads its library only when it runs

        prefetch(
            cache, clip=clip, platform=ai2thor_platform, commit=ai2thor_commit, with_ai2thor=ai2thor, say=typer.echo
        )
