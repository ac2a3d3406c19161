"""Settings of ``colman eval``: which agent, which fixed episodes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from colman.config.core import ConfigBase, option
from colman.errors import ConfigError
from colman.paths import folder_target
from colman.scenes import resolve_scenes


@dataclass(frozen=True)
class EvalConfig(ConfigBase):
    section = "eval"

    agent: str = option(
        "expert",
        "Agent to score: the shortest-path expert, uniform random actions, a trained policy checkpoint "
        "(--checkpoint), or your own as package.module:factory (importable; factory(configs) returns an object with "
        "reset(env, episode) and act(observations, infos); see docs/eval.md).",
        choices=("expert", "random", "checkpoint"),
        or_factory=True,
    )
    checkpoint: str | None = option(
        None,
        "Policy checkpoint to score (implies --agent checkpoint): a .pt file from colman train, a run directory, "
        "or a run's name in --runs-dir (its checkpoints/last.pt).",
    )
    split: str = option(
        "val",
        "Fixed evaluation episodes of the validation (FloorPlan221-225) or test (226-230) scenes.",
        choices=("val", "test"),
    )
    episodes: int | None = option(
        None,
        "Episodes PER SCENE, so the total is this times the number of scenes (5 for --split val or test; default: "
        "200 per scene for generated sets, all for --episodes-file); the first N of each scene's fixed list.",
        min=1,
        max=100_000,
    )
    only_scenes: str | None = option(
        None, "Score only these scenes (a set or comma-separated names) instead of the split's.", cli="scenes"
    )
    episodes_file: str | None = option(
        None,
        "Episode set JSON to replay (e.g. the episodes.json of an earlier eval "
        "run) instead of the generated fixed sets.",
    )
    episodes_dir: str | None = option(
        None,
        "Folder caching the generated fixed episode sets (default: "
        "$COLMAN_CACHE_DIR/episodes, else ~/.cache/colman/episodes).",
    )
    episode_seed: int = option(
        0,
        "Seed of the fixed episode sets; keep 0 so every model is scored on the same episodes.",
        min=0,
        cli_hidden=True,
    )
    workers: int = option(
        1, "Evaluation processes, each with its own simulator (1: serial, in this process).", min=1, max=256
    )

    def validate(self) -> None:
        if self.agent == "checkpoint" and not self.checkpoint:
            raise ConfigError("--agent checkpoint needs --checkpoint PATH (a checkpoint written by colman train)")
        if self.only_scenes is not None:
            resolve_scenes(self.only_scenes)
        if self.episodes_dir:
            folder_target(Path(self.episodes_dir).expanduser(), "--episodes-dir")  # not a file, nor under one

    @property
    def default_episodes(self) -> int:
        return 200 if self.episodes is None else self.episodes
