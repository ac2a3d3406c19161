"""Fixed evaluation episode sets: deterministic lists per scene, generated once, cached as JSON and reloaded.

Episode k of a scene is drawn with its own seed ``(episode_seed, FIXED_SEED, scene number, scene type, k)``, so the
list is the same on every machine, does not depend on how many episodes are asked for (a smaller N is a prefix of a
larger one) and never on the run's seed: every model is scored on the same episodes.

The cache (``--episodes-dir``; default ``$COLMAN_CACHE_DIR/episodes``, else ``~/.cache/colman/episodes``) holds one
file per backend, scene and scene type, named by a digest of what the episodes depend on (grid, visibility
distance, camera horizon, FOV, minimum pickup distance, action set, seed, and the target classes,
``max_start_steps`` and ``sample_tries`` when not at their defaults). A static scene without any of the target
classes is left out of the set with a logged warning (the error names the class when no scene has it).
Each file also records a fingerprint of the scene as the backend builds it; if the scene changed since (a new
simulator version), the file is regenerated. The embedded backend draws them at one frame size (:data:`DRAW_SIZE`)
whatever the caller renders at, so the frame size is rightly not part of the key.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from colman.classes import DEFAULT_TARGET
from colman.config import SimConfig, TaskConfig
from colman.errors import DataError
from colman.scenes import scene_number
from colman.sim import make_backend
from colman.tasks.episodes import VERSION, EpisodeSpec, key_digest, read_episode_file, write_episode_file
from colman.tasks.furnlift import FIXED_SET_TRIES, FurnLiftTask, TargetAbsentError

FIXED_SEED = 20_200_229  # any fixed number: the date of Cordial Sync's released FurnLift checkpoints
DEFAULT_PER_SCENE = 200
#: Frame size at which the embedded backend draws fixed episodes, whatever size the caller renders at. Its
#: visibility (an object with at least one pixel in the frame) depends on the resolution, and the goal poses of a
#: fixed set must not depend on which model (84 px CNN, 224 px CLIP, a 16 px test) first filled the cache.
DRAW_SIZE = 84
_log = logging.getLogger(__name__)


def default_cache_dir() -> Path:
    root = os.environ.get("COLMAN_CACHE_DIR")
    return (Path(root) if root else Path.home() / ".cache" / "colman") / "episodes"


def episode_key(sim: SimConfig, task: TaskConfig, episode_seed: int = 0) -> dict[str, Any]:
    """What a fixed episode depends on (besides the scene): files with another key are not reused."""
    key = {
        "version": VERSION,
        "backend": sim.backend,
        "scene_type": task.scene_type,
        "grid_size": sim.grid_size,
        "visibility_distance": sim.visibility_distance,
        "horizon": sim.horizon,
        "fov": sim.fov,
        "min_pickup_distance": task.min_pickup_distance,
        "action_set": task.action_set,
        "episode_seed": episode_seed,
    }
    if task.targets != (DEFAULT_TARGET,):  # left out for the paper's TV, so its cache files keep their names
        key["targets"] = list(task.targets)
    if task.max_start_steps:  # easy episodes only; left out at 0 so the paper-sampling cache files keep their names
        key["max_start_steps"] = task.max_start_steps
    default_tries = TaskConfig.__dataclass_fields__["sample_tries"].default
    if task.sample_tries != default_tries:  # it changes which starts are kept; left out at the default, as above
        key["sample_tries"] = task.sample_tries
    return key


def episode_seed(scene: str, scene_type: str, index: int, base: int = 0) -> tuple[int, ...]:
    return (int(base), FIXED_SEED, scene_number(scene), 0 if scene_type == "static" else 1, int(index))


def generate(
    task: FurnLiftTask, scene: str, indices: Sequence[int], base: int = 0, on_episode: Callable[[], None] | None = None
) -> list[EpisodeSpec]:
    """Draw episodes ``indices`` of ``scene`` (each from its own seed)."""
    out = []
    for k in indices:
        seed = episode_seed(scene, task.task.scene_type, k, base)
        rng = np.random.default_rng(list(seed))
        out.append(task.sample(scene, rng, index=k, seed=seed, tries=FIXED_SET_TRIES))
        if on_episode is not None:
            on_episode()
    return out


def cache_path(cache_dir: Path, key: dict[str, Any], scene: str) -> Path:
    return cache_dir / f"{key['backend']}-{scene}-{key['scene_type']}-{key_digest(key)}.json"


def fixed_episodes(
    task: FurnLiftTask,
    scenes: Sequence[str],
    per_scene: int = DEFAULT_PER_SCENE,
    *,
    cache_dir: str | Path | None = None,
    base: int = 0,
    on_generated: Callable[[], None] | None = None,
) -> tuple[list[EpisodeSpec], dict[str, str]]:
    """The first ``per_scene`` fixed episodes of each scene, generating (and caching) what is missing.

    Returns (episodes in scene order, {scene: scene digest}).
    """
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = episode_key(task.sim, task.task, base)
    drawing: FurnLiftTask | None = None
    episodes: list[EpisodeSpec] = []
    digests: dict[str, str] = {}
    skipped: list[str] = []
    try:
        for scene in scenes:
            digest = task.scene_digest(scene)
            digests[scene] = digest
            path = cache_path(root, key, scene)
            have: list[EpisodeSpec] = []
            if path.is_file():
                try:
                    data = read_episode_file(path)
                    if data["key"] == key and data["scene_digests"].get(scene) == digest:
                        have = [e for e in data["episodes"] if e.scene == scene]
                except DataError:
                    have = []  # a damaged cache file is regenerated
            if [e.index for e in have] != list(range(len(have))):
                have = []
            if len(have) < per_scene:
                if drawing is None:
                    drawing = _drawing_task(task)
                try:
                    have += generate(drawing, scene, range(len(have), per_scene), base, on_generated)
                except TargetAbsentError as e:  # a static scene without the target class: not this set's scene
                    _log.warning("%s; leaving the scene out", e)
                    skipped.append(str(e))
                    del digests[scene]
                    continue
                write_episode_file(path, key, {scene: digest}, have)
            episodes += have[:per_scene]
    finally:
        if drawing is not None and drawing is not task:
            drawing.backend.stop()
    if not episodes and skipped:
        raise DataError(f"{skipped[0]} (nor has any other of the {len(skipped)} scenes)")
    return episodes, digests


def _drawing_task(task: FurnLiftTask) -> FurnLiftTask:
    """The task that draws fixed episodes: ``task`` itself, or on the embedded backend at another frame size, the
    same rules over a controller of its own at :data:`DRAW_SIZE` (AI2-THOR's visibility is a raycast, not pixels)."""
    if task.sim.backend != "embedded" or task.sim.size == DRAW_SIZE:
        return task
    sim = task.sim.replace(size=DRAW_SIZE)
    return FurnLiftTask(make_backend(sim), sim, task.task)


def load_episodes(
    path: str | Path,
    sim: SimConfig,
    task: TaskConfig,
    scenes: Sequence[str] | None = None,
    per_scene: int | None = None,
) -> list[EpisodeSpec]:
    """Episodes from a file (optionally only some scenes, the first ``per_scene`` of each); checks the settings."""
    data = read_episode_file(path)
    key = data["key"]
    mine = episode_key(sim, task, key.get("episode_seed", 0))
    # what the start poses and the stored goal poses depend on (fov too: the goals are where the TV is visible)
    for k in ("backend", "scene_type", "grid_size", "visibility_distance", "horizon", "fov", "min_pickup_distance"):
        if k in key and key[k] != mine[k]:
            flag = "--" + k.replace("_", "-")
            raise DataError(
                f"episode file {path} was made with {k} = {key[k]!r}, this run has {mine[k]!r}; "
                f"pass {flag} {key[k]} or use another file"
            )
    eps = data["episodes"]
    if scenes is not None:
        eps = [e for e in eps if e.scene in set(scenes)]
    if per_scene is not None:
        counts: dict[str, int] = {}
        kept = []
        for e in eps:
            counts[e.scene] = counts.get(e.scene, 0) + 1
            if counts[e.scene] <= per_scene:
                kept.append(e)
        eps = kept
    if not eps:
        raise DataError(f"episode file {path} has no episodes for the chosen scenes; check --scenes")
    return eps
