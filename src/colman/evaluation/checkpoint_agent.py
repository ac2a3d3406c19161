"""A trained checkpoint as a ``colman eval`` agent (the evaluator's Agent interface: reset / act).

``colman eval --checkpoint PATH`` (or ``--agent checkpoint --checkpoint PATH``) scores the checkpoint on the fixed
episode sets with the evaluator's own machinery (same episodes, same tables as the expert and random agents).
The policy samples from its joint policy with a generator seeded per episode, as during validation, so a
checkpoint always gets the same numbers; frames are rendered at the model's input size. Each episode record
also gets the joint-policy diagnostics (invalid probability mass, distance to rank one; means over its steps).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from colman.config.settings import EvalSettings, TrainSettings
from colman.errors import ConfigError
from colman.evaluation.trained_task import trained_task
from colman.rl.adapters import GoalObservation
from colman.rl.checkpoint import load_checkpoint, restore_model
from colman.rl.episode_loop import PolicyActor
from colman.rl.problems import Problem
from colman.scenes import scene_number


def policy_of(ck: dict[str, Any]) -> tuple[Any, TrainSettings]:
    """(policy adapter, training configs) of a checkpoint that was read: its model built from its configs, with
    its weights, in eval mode."""
    configs = TrainSettings.from_recorded(ck["configs"])
    problem = Problem(ck.get("problem", "furnlift"), configs)
    model = problem.build_model()
    restore_model(model, ck)
    model.eval()
    return problem.policy(model), configs


def checkpoint_name(path: str, episodes: int) -> str:
    """'RUN-ep0000100' for runs/RUN/checkpoints/<any>.pt (last.pt too): the training run and its episode count."""
    p = Path(path)
    run = p.parent.parent.name if p.parent.name == "checkpoints" else p.stem
    return f"{run}-ep{episodes:07d}"


class CheckpointAgent:
    """Evaluator agent over a training checkpoint (``settings.eval.checkpoint``): the policy acts through the
    episode loop's :class:`~colman.rl.episode_loop.PolicyActor`, as in validation."""

    needs_frames = True

    def __init__(self, configs: Mapping[str, Any], checkpoint: dict[str, Any] | None = None) -> None:
        """``checkpoint``: the checkpoint dict already read (``colman eval`` reads it once); by default it is read
        from ``--checkpoint`` (what each ``--workers`` process does)."""
        settings = EvalSettings.from_configs(configs)  # the evaluator hands every agent factory its mapping
        ck = checkpoint if checkpoint is not None else load_checkpoint(str(settings.eval.checkpoint))
        self.policy, self.train_configs = policy_of(ck)
        self.seed = settings.run.seed
        self.agents: list[str] = []
        self.episodes = int(ck["counters"].get("episodes", 0))
        self.name = checkpoint_name(ck["path"], self.episodes)
        self.actor: PolicyActor | None = None

    def reset(self, env: Any, episode: Any) -> None:
        self.env = env  # the expert's joint action at each step, for the diagnostics (it plans; it does not act)
        self.agents = list(env.possible_agents)
        names = list(env.action_names)
        pickup = names.index("Pickup") if len(self.agents) == 2 and "Pickup" in names else None
        if self.actor is None or self.actor.pickup != pickup:
            self.actor = PolicyActor(self.policy, pickup)
        self.actor.begin(episode, self.seed * 1_000_003 + scene_number(episode.scene) * 10_007 + max(episode.index, 0))

    def act(self, observations: Mapping[str, Any], infos: Mapping[str, Any]) -> dict[str, int]:
        assert self.actor is not None, "reset() starts an episode"
        frames = GoalObservation(
            np.stack([observations[a]["rgb"] for a in self.agents]), infos[self.agents[0]]["target"]
        )
        expert = getattr(self.env, "expert_action_indices", None)
        actions = self.actor.act(frames, expert() if expert is not None and self.actor.pickup is not None else None)
        return {a: int(x) for a, x in zip(self.agents, actions, strict=True)}

    def episode_metrics(self) -> dict[str, float]:
        """The joint-policy diagnostics of the episode that just ended (means over its joint steps)."""
        return self.actor.metrics() if self.actor is not None else {}


def prepare_checkpoint_eval(
    settings: EvalSettings, given: Mapping[str, set[str]] | None = None
) -> tuple[EvalSettings, CheckpointAgent]:
    """For ``colman eval --checkpoint``: read the checkpoint once and build its agent; use the checkpoint agent,
    render at the model's input size, and score the task the policy was trained on
    (:func:`colman.evaluation.trained_task.trained_task`: every option that defines the episodes, unless ``given``
    ({section: fields} the user set) names it; each difference is printed)."""
    ev = settings.eval
    ck = load_checkpoint(str(ev.checkpoint))
    problem = ck.get("problem", "furnlift")
    if problem != "furnlift":  # its model does not read FurnLift frames: refuse before a run directory exists
        raise ConfigError(
            f"checkpoint {ev.checkpoint} was trained on the {problem!r} problem (trainer tests), not FurnLift; "
            f"colman eval scores FurnLift policies"
        )
    if ev.agent != "checkpoint":
        settings = settings.replace(eval=ev.replace(agent="checkpoint"))
    agent = CheckpointAgent(settings, ck)
    size = getattr(agent.policy.model, "input_size", None)
    if size:
        settings = settings.replace(sim=settings.sim.replace(size=int(size)))
    settings, lines = trained_task(settings, agent.train_configs, given)
    for line in lines:
        print(line)
    return settings, agent
