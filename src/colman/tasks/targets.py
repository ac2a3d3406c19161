"""Which object an episode lifts (``--target``): its class, drawn per episode, and the scene's own object of it.

Pure functions over the scene's object metadata, shared by the FurnLift set-up (:mod:`colman.tasks.furnlift`) on
every backend. See docs/task.md, "The target".
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from colman.errors import DataError


class EpisodeDrawError(DataError):
    """No valid FurnLift episode could be drawn in a scene within the tries it was given."""


class TargetAbsentError(EpisodeDrawError):
    """A scene has no object of the target class where one is needed (a static scene, or a dynamic one on
    AI2-THOR): fixed sets leave the scene out, training draws another."""


def own_objects_only(scene_type: str, backend: str) -> bool:
    """Whether the target must be the scene's own object: static scenes, and AI2-THOR, which places a dynamic
    target by moving the scene's own object (sim/thor_emulate.py); the embedded simulator places any class."""
    return scene_type == "static" or backend != "embedded"


def draw_target(targets: Sequence[str], rng: np.random.Generator, scene_types: Callable[[], set[str]] | None) -> str:
    """The episode's class: uniform over ``targets`` (those the scene has, when ``scene_types`` is given and some
    are there). Drawn only when there is a choice, so a one-class task draws exactly the episodes it drew before
    targets existed."""
    if scene_types is not None and len(targets) > 1:
        have = scene_types()
        targets = tuple(t for t in targets if t in have) or tuple(targets[:1])  # none: the caller's one-line error
    return targets[int(rng.integers(len(targets)))] if len(targets) > 1 else targets[0]


def scene_object(objects: Sequence[Mapping[str, Any]], target: str, scene: str, attempt: int = 0) -> str:
    """The scene's own object of ``target``: by id, the first on the first try, the next on the next (a room with
    one TV always gets it; one with three floor lamps tries each in turn). TargetAbsentError without one."""
    ids = sorted(str(o["objectId"]) for o in objects if o["objectType"] == target)
    if not ids:
        raise TargetAbsentError(
            f"scene {scene} has no {target}; use --scene-type dynamic, another scene or another --target"
        )
    return ids[attempt % len(ids)]


def check_movable(objects: Sequence[Mapping[str, Any]], target: str, scene: str, backend: str) -> None:
    """A dynamic target on a backend that moves the scene's own object: the scene must have one."""
    if not any(o["objectType"] == target for o in objects):
        raise TargetAbsentError(
            f"scene {scene} has no {target} and the {backend} backend can only move a scene's own object; "
            "choose another --target or scene"
        )
