"""FurnLift task settings (rules, rewards, episode cap). See docs/task.md for each rule and its source."""

from __future__ import annotations

from dataclasses import dataclass

from colman.classes import DEFAULT_TARGET, LIFTABLE, SEEN_TARGETS, UNSEEN_TARGETS
from colman.config.core import ConfigBase, option
from colman.errors import ConfigError
from colman.scenes import resolve_scenes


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
    target: str = option(
        "Television",
        "What the agents find and lift: a liftable class or comma-separated classes, one drawn per episode "
        "(the paper's: Television).",
    )
    target_split: str = option(
        "given",
        "given: the --target list; seen / unseen: the default split of the liftable classes (docs/task.md), "
        "e.g. train on seen, evaluate on unseen.",
        choices=("given", "seen", "unseen"),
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
    success_reward: float = option(
        1.0, "Reward of each agent on the joint step that lifts the TV (no step penalty then).", min=-100.0, max=100.0
    )
    step_penalty: float = option(-0.01, "Reward of each agent on every other joint step.", min=-10.0, max=10.0)
    failed_action_penalty: float = option(
        -0.02,
        "Extra reward when an agent's action fails (a failed Pickup is a failed action too).",
        min=-10.0,
        max=10.0,
    )
    failed_pickup_penalty: float = option(
        -0.1,
        "Extra reward for a Pickup on a step that does not lift the TV "
        "(in Cordial Sync's code, not in the paper; 0 turns it off).",
        min=-10.0,
        max=10.0,
    )
    max_start_steps: int = option(
        0,
        "Easy episodes (curricula, learning tests): start both agents at most this many joint steps (shortest "
        "pose-graph paths) from a valid goal pose pair. 0 = off: starts drawn uniformly, as the paper does.",
        min=0,
        max=1000,
    )
    pickup_height: float = option(
        1.0, "Metres the TV is raised on success (Cordial Sync's PICK_UP_HEIGHT).", min=0.0, max=5.0, cli_hidden=True
    )
    sample_tries: int = option(
        10,
        "Start-pose draws per TV placement before a new scene / placement is tried.",
        min=1,
        max=1000,
        cli_hidden=True,
    )

    def validate(self) -> None:
        resolve_scenes(self.scenes)
        targets = parse_targets(self.target)
        if self.target_split != "given" and targets != (DEFAULT_TARGET,):
            raise ConfigError(
                f"task.target_split = {self.target_split} picks the target classes itself; drop --target "
                f"{self.target} or pass --target-split given"
            )
        if self.max_agent_steps % 2:
            raise ConfigError(
                f"task.max_agent_steps = {self.max_agent_steps} must be even (two agents act on each "
                "joint step); pass --max-agent-steps with an even number"
            )

    @property
    def targets(self) -> tuple[str, ...]:
        """The target classes episodes draw from (the split's, or the --target list)."""
        if self.target_split == "seen":
            return SEEN_TARGETS
        if self.target_split == "unseen":
            return UNSEEN_TARGETS
        return parse_targets(self.target)


def parse_targets(text: str) -> tuple[str, ...]:
    """``"Television,ArmChair"`` -> the classes, checked against the liftable ones (ConfigError, one line)."""
    by_lower = {c.lower(): c for c in LIFTABLE}
    given = [t.strip() for t in str(text).split(",") if t.strip()]
    names = tuple(dict.fromkeys(by_lower.get(t.lower(), t) for t in given))
    bad = [n for n in names if n not in LIFTABLE]
    if bad or not names:
        what = ", ".join(bad) if bad else "nothing"
        raise ConfigError(
            f"task.target names {what}, not a liftable class; pass --target with some of {', '.join(LIFTABLE)}"
        )
    return names
