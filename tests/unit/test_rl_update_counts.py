"""How many optimiser steps each trainer takes per episode: what decides how far the weights move per episode
(Adam moves each weight by about the learning rate per step, whatever the batch), pinned so a change is seen.

The toy problem with the expert acting on every step (DAgger warm start, expert probability 1): the episodes' lengths
come from the seeded starts and the expert's integer moves, not from the model, so the counts hold on every CPU.
"""

from __future__ import annotations

import pytest
import torch

from colman.cli.app import main
from colman.rl.checkpoint import load_checkpoint


def _run(tmp_path, name: str, *trainer: str, rollout: tuple[str, ...] = ("--rollout", "3")) -> dict:
    cfg = tmp_path / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\n')
    args = ["train", "--config", str(cfg), *trainer, "--episodes", "24", *rollout, "--warm-episodes", "1000",
            "--expert-prob", "1.0", "--val-every", "0", "--no-emissions", "--no-progress", "--seed", "1",
            "--runs-dir", str(tmp_path / "runs"), "--name", name]  # fmt: skip
    assert main(args) == 0
    return dict(load_checkpoint(tmp_path / "runs" / name / "checkpoints" / "last.pt")["counters"])


def test_updates_per_episode_of_each_trainer(tmp_path) -> None:
    torch.set_num_threads(1)
    hog = _run(tmp_path, "hogwild", "--trainer", "hogwild", "--serial")
    bat = _run(tmp_path, "batched", "--trainer", "batched", "--envs", "4", "--algo", "a3c")
    assert hog["episodes"] == bat["episodes"] == 24
    assert hog["agent_steps"] == bat["agent_steps"] == 178  # the same 24 expert-driven episodes: 89 joint steps
    # hogwild (the reference's A3C): one update per rollout of one environment, ceil(length / 3) per episode
    assert hog["updates"] == 36
    # batched: one update per 3 joint steps of all 4 environments in lockstep: 89 / 12 -> 8 rollouts
    assert bat["updates"] == 8
    assert hog["updates"] / hog["episodes"] == pytest.approx(1.5) and bat["updates"] / bat["episodes"] < 0.34
    # --algo ppo: passes x minibatches steps per rollout of the same 8 rollouts
    ppo = _run(tmp_path, "ppo", "--trainer", "batched", "--envs", "4", "--algo", "ppo", "--ppo-epochs", "2",
               "--ppo-minibatches", "2")  # fmt: skip
    assert ppo["agent_steps"] == 178 and ppo["updates"] == 8 * 2 * 2


def test_updates_per_episode_of_the_batched_default(tmp_path) -> None:
    """--trainer batched with --rollout, --algo and --ppo-minibatches left to it: the recipe (10 joint steps, PPO,
    2 passes x 4 minibatches), recorded in the checkpoint as what ran; hogwild keeps the reference's 50 steps."""
    torch.set_num_threads(1)
    hog = _run(tmp_path, "hogwild", "--trainer", "hogwild", "--serial", rollout=())
    bat = _run(tmp_path, "batched", "--trainer", "batched", rollout=())
    assert hog["agent_steps"] == bat["agent_steps"] == 178
    # hogwild: one update per episode (all 24 are shorter than 50 joint steps)
    assert hog["updates"] == 24
    # batched: the 24 episodes on 8 environments (the default) in lockstep, 3 each, end within 2 rollouts of 10
    # joint steps, each 2 passes x 4 minibatch steps
    assert bat["updates"] == 2 * 2 * 4
    recorded = load_checkpoint(tmp_path / "runs" / "batched" / "checkpoints" / "last.pt")["configs"]["train"]
    assert (recorded["rollout"], recorded["algo"], recorded["ppo_minibatches"], recorded["envs"]) == (10, "ppo", 4, 8)
    recorded = load_checkpoint(tmp_path / "runs" / "hogwild" / "checkpoints" / "last.pt")["configs"]["train"]
    assert (recorded["rollout"], recorded["algo"]) == (50, "a3c")
