"""The small FurnLift set-up that the batched learner's tests roll out: one static room, starts within 2 joint
steps of a goal pose pair, a 12 agent-step cap, so that episodes end inside an 8-step rollout; the DAgger warm start
takes the expert's action on 40% of the steps (segments with and without expert steps)."""

from __future__ import annotations

from colman.config import A3CConfig, DaggerConfig, ModelConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings


def small_furnlift_settings(head: str) -> TrainSettings:
    return TrainSettings.from_configs(
        {
            "sim": SimConfig(),
            "task": TaskConfig(scenes="FloorPlan201", scene_type="static", max_start_steps=2, max_agent_steps=12),
            "model": ModelConfig(encoder="cnn", head=head),
            "train": A3CConfig(rollout=8),
            "dagger": DaggerConfig(warm_episodes=1_000_000, expert_prob=0.4),
        }
    )
