"""The task a checkpoint is scored on: the one it was trained on, except where the user says otherwise.

``colman eval --checkpoint`` takes every option that defines the episodes from the training run's configs: all of
``[task]`` (scene type, targets, action set, episode cap, pickup distance, rewards, easy starts, ...) but its
training scenes, and the ``[sim]`` options that decide what the agents see and how their actions move them
(:data:`SIM_FIELDS`). An option set on the command line or in the ``--config`` file wins, and each option that then
differs from the training run's is said in one line (``--max-start-steps 0 (trained with 3)``), so a number is
never scored on another task silently.

Scenes are not taken from the training run: eval scores its ``--split`` (val by default: rooms a policy trained on
the training scenes never saw) or ``--scenes``. A run trained on other scenes than the training set (one room, say)
gets one line naming them and the option that scores them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

from colman.config.core import ConfigBase
from colman.config.settings import EvalSettings, TrainSettings
from colman.config.task import TaskConfig
from colman.scenes import resolve_scenes, split_scenes

C = TypeVar("C", bound=ConfigBase)

#: The simulator options that define the episodes (what the agents see, how far they move and turn, when the target
#: counts as visible). The backend, the caches and AI2-THOR's process options are the machine's, not the task's; the
#: frame size is the model's (set from its input size).
SIM_FIELDS = ("agents", "grid_size", "rotate_step", "horizon", "fov", "visibility_distance", "visible_agents")
#: ``[task]`` options left to the evaluation: the training scenes (eval scores the split's, or --scenes).
TASK_OWN = ("scenes",)
#: Options that are one choice: setting one of them on the command line takes the others from the command line too
#: (``--target-split unseen`` must not meet the training run's ``--target Television,Safe``).
LINKED = (frozenset({"target", "target_split"}),)


def _flag(cfg: ConfigBase, name: str, value: Any) -> str:
    """An option as typed: ``--max-start-steps 3``, ``--no-visible-agents``."""
    field = next(f for f in dataclasses.fields(cfg) if f.name == name)
    flag = (field.metadata.get("cli") or name).replace("_", "-")
    if isinstance(value, bool):
        return f"--{flag}" if value else f"--no-{flag}"
    return f"--{flag} {value}"


def _as_trained(cfg: C, trained: C, names: tuple[str, ...], given: set[str]) -> tuple[C, list[str]]:
    """``cfg`` with ``names`` taken from ``trained`` unless ``given``; and a line per option that then differs."""
    for group in LINKED:
        if given & group:
            given = given | group
    taken = cfg.replace(**{n: getattr(trained, n) for n in names if n not in given})
    lines = []
    for n in names:
        now, then = getattr(taken, n), getattr(trained, n)
        if now != then:
            was = _flag(trained, n, then) if isinstance(then, bool) else str(then)
            lines.append(f"{_flag(taken, n, now)} (trained with {was})")
    return taken, lines


def trained_task(
    settings: EvalSettings, trained: TrainSettings, given: Mapping[str, set[str]] | None = None
) -> tuple[EvalSettings, list[str]]:
    """``settings`` with the training run's task and episode-defining simulator options where ``given``
    ({section: fields} the user set) does not name them; and the lines to print: one per option that differs from
    the training run's, and one when the run trained on other scenes than the evaluation scores."""
    given = given or {}
    task_names = tuple(f.name for f in dataclasses.fields(TaskConfig) if f.name not in TASK_OWN)
    sim, sim_lines = _as_trained(settings.sim, trained.sim, SIM_FIELDS, set(given.get("sim", ())))
    task, task_lines = _as_trained(settings.task, trained.task, task_names, set(given.get("task", ())))
    lines = [f"not as trained: {line}" for line in sim_lines + task_lines]
    ev = settings.eval
    if trained.task.scenes != TaskConfig.__dataclass_fields__["scenes"].default and not (
        ev.only_scenes or ev.episodes_file
    ):
        scenes = split_scenes(ev.split)
        unseen = ", rooms it never saw" if not set(scenes) & set(resolve_scenes(trained.task.scenes)) else ""
        lines.append(
            f"trained on {trained.task.scenes}; scoring the {ev.split} scenes ({scenes[0]}-{scenes[-1]}{unseen}): "
            f"--scenes {trained.task.scenes} scores the ones it trained on"
        )
    return settings.replace(sim=sim, task=task), lines
