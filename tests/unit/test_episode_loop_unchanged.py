"""The one episode loop (colman.rl.episode_loop) gives validation and ``colman eval --checkpoint`` the very numbers
they gave when each ran its own loop.

tests/fixtures/before_one_of_each/episode_loop.json was written by colman before the loops were merged (commit
e59ab25, ``make.py`` beside it): a seeded, untrained FurnLift model scored on two validation episodes and, written
as a training checkpoint, by ``colman eval`` on two episodes. Equal means equal: every metric, bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from colman.cli.app import main
from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.rl.checkpoint import save_checkpoint
from colman.rl.episode_loop import run_episodes
from colman.rl.furnlift_adapter import FurnLiftPolicy, FurnLiftTrainEnv, build_furnlift_model

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "before_one_of_each"


def _configs() -> dict:
    task = TaskConfig(scenes="FloorPlan201", scene_type="static", max_agent_steps=40)
    return {"run": RunConfig(), "sim": SimConfig(), "task": task, "model": ModelConfig(),
            "train": A3CConfig(val_scenes="FloorPlan201"), "dagger": DaggerConfig(), "emissions": EmissionsConfig()}  # fmt: skip


def _model(cfgs: dict) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_furnlift_model(cfgs)


def test_validation_and_checkpoint_eval_score_as_before(tmp_path, monkeypatch):
    monkeypatch.setenv("COLMAN_CACHE_DIR", str(tmp_path / "cache"))
    before = json.loads((FIXTURES / "episode_loop.json").read_text())
    cfgs = _configs()
    model = _model(cfgs)
    env = FurnLiftTrainEnv(cfgs, "val")
    try:
        rows = run_episodes(env, FurnLiftPolicy(model), env.eval_keys("val", 2), seed=7)
    finally:
        env.close()
    assert rows == before["validation"]

    ck = save_checkpoint(tmp_path / "last.pt", model=model, optimizer=None, counters={"episodes": 0}, configs=cfgs,
                         problem="furnlift")  # fmt: skip
    runs = tmp_path / "runs"
    assert main(["eval", "--checkpoint", str(ck), "--scenes", "FloorPlan201", "--episodes", "2", "--runs-dir",
                 str(runs), "--name", "ev", "--no-emissions"]) == 0  # fmt: skip
    records = [json.loads(line) for line in (runs / "ev" / "episodes.jsonl").read_text().splitlines()]
    assert records == before["eval"]
