"""FurnLift task settings."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option


@dataclass(frozen=True)
class TaskConfig(ConfigBase):
    section = "task"

    scenes: str = option(
        "living-train",
        "Scenes: a set (living, living-train, living-val, living-test) or comma-separated names such as "
        "FloorPlan201,FloorPlan202.",
    )
    scene_type: str = option(
        "dynamic",
        "static: the scene's own TV stays put; dynamic: a TV is placed at a random free "
        "floor spot each episode (the paper's S/D).",
        choices=("static", "dynamic"),
    )
    action_set: str = option(
        "code",
        "code: MoveAhead, RotateLeft, RotateRight, Pass, Pickup (what produced the paper's "
        "numbers); paper: adds MoveLeft and MoveRight (the paper's 7 actions).",
        choices=("code", "paper"),
    )
    max_agent_steps: int = option(
        500, "Episode cap in agent-steps, counted over both agents (500 = 250 joint steps).", min=2, max=100_000
    )
    min_pickup_distance: int = option(
        8, "Agents must be at least this many grid steps apart (Manhattan) to lift the TV.", min=0, max=100
    )
