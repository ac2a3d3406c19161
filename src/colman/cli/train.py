"""``colman train``: A3C with a DAgger warm start."""

from __future__ import annotations

import inspect

import typer

from colman.cli.options import Configs, Given, config_command
from colman.config.settings import TrainSettings
from colman.errors import ConfigError

SECTIONS = TrainSettings.classes()

EXTRA = [
    inspect.Parameter(
        "resume",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(
            None,
            "--resume",
            metavar="RUN",
            help="Continue run RUN (in --runs-dir) from its last checkpoint, with the configs it was started with.",
        ),
        annotation=str | None,
    ),
    inspect.Parameter(
        "no_progress",
        inspect.Parameter.KEYWORD_ONLY,
        default=typer.Option(False, "--no-progress", help="No progress bar (batch jobs)."),
        annotation=bool,
    ),
]


def register(app: typer.Typer) -> None:
    @config_command(
        app,
        "train",
        SECTIONS,
        help="Train a FurnLift policy with hogwild A3C and a DAgger warm start; checkpoints, --resume, TensorBoard.",
        extra=EXTRA,
        common=("scenes", "scene_type", "encoder", "head", "episodes", "workers", "name", "runs_dir"),
    )
    def train(
        configs: Configs, resume: str | None = None, no_progress: bool = False, given: Given | None = None
    ) -> None:
        if resume is not None and not resume.strip():  # '' would otherwise start a new run
            raise ConfigError("--resume needs the name of the run to continue (a folder in --runs-dir)")
        settings = TrainSettings.from_configs(configs)
        if settings.train.distributed:  # one rank of torchrun / srun
            # start-up time: a command loads its library only when it runs
            from colman.rl.session import run_distributed

            run_distributed(settings, resume=resume, progress=not no_progress, explicit=given)
            return
        from colman.rl.session import run_training  # start-up time: a command loads its library only when it runs

        run_training(settings, resume=resume, progress=not no_progress, explicit=given)
