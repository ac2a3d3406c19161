"""``colman eval --checkpoint`` scores the task the policy was trained on: every option that defines the episodes
comes from the checkpoint unless the command line (or --config) sets it, and each difference is printed."""

from __future__ import annotations

import json

import torch

from colman.cli.app import main
from colman.config import A3CConfig, DaggerConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.rl.checkpoint import save_checkpoint
from colman.rl.problems import Problem

TRAINED = TaskConfig(scenes="FloorPlan201", scene_type="static", max_start_steps=3, max_agent_steps=40,
                     step_penalty=-0.05, failed_pickup_penalty=0.0)  # fmt: skip


def _checkpoint(tmp_path):
    """runs/easy/checkpoints/last.pt of an untrained CNN+SYNC policy 'trained' with non-default task options."""
    settings = TrainSettings(run=RunConfig(name="easy"), sim=SimConfig(visibility_distance=1.5), task=TRAINED,
                             model=ModelConfig(cnn_channels=8), train=A3CConfig(episodes=1), dagger=DaggerConfig())  # fmt: skip
    torch.manual_seed(0)
    model = Problem("furnlift", settings).build_model()
    folder = tmp_path / "runs" / "easy" / "checkpoints"
    folder.mkdir(parents=True)
    save_checkpoint(folder / "last.pt", model=model, optimizer=None, counters={"episodes": 1}, configs=settings,
                    problem="furnlift")  # fmt: skip


def _eval(tmp_path, capsys, name, *args):
    capsys.readouterr()
    code = main(["eval", "--checkpoint", "easy", "--scenes", "FloorPlan221", "--episodes", "2", "--name", name,
                 "--runs-dir", str(tmp_path / "runs"), "--episodes-dir", str(tmp_path / "cache"), "--no-emissions",
                 *args])  # fmt: skip
    assert code == 0
    run = tmp_path / "runs" / name
    config = json.loads((run / "config.json").read_text())["configs"]
    key = json.loads((run / "episodes.json").read_text())["key"]
    rows = [json.loads(x) for x in (run / "episodes.jsonl").read_text().splitlines()]
    return " ".join(capsys.readouterr().out.split()), config, key, rows


def test_a_bare_eval_draws_the_episodes_with_every_trained_task_option(tmp_path, capsys):
    _checkpoint(tmp_path)
    out, config, key, rows = _eval(tmp_path, capsys, "bare")
    task = config["task"]
    assert task["max_start_steps"] == 3 and task["max_agent_steps"] == 40 and task["scene_type"] == "static"
    assert task["step_penalty"] == -0.05 and task["failed_pickup_penalty"] == 0.0
    assert config["sim"]["visibility_distance"] == 1.5
    assert key["max_start_steps"] == 3 and key["visibility_distance"] == 1.5 and key["scene_type"] == "static"
    assert len(rows) == 2 and all(r["ep_length"] <= 40 for r in rows)
    assert all(r["optimal_agent_steps"] <= 2 * (3 + 1) for r in rows)  # starts within 3 joint steps of a goal pair
    assert "trained with" not in out  # nothing differs: nothing to say


def test_an_override_is_used_and_printed_beside_the_trained_value(tmp_path, capsys):
    _checkpoint(tmp_path)
    out, config, key, _ = _eval(tmp_path, capsys, "hard", "--max-start-steps", "0", "--visibility-distance", "1.25")
    assert config["task"]["max_start_steps"] == 0 and "max_start_steps" not in key
    assert config["task"]["max_agent_steps"] == 40 and config["sim"]["visibility_distance"] == 1.25
    assert "--max-start-steps 0 (trained with 3)" in out
    assert "--visibility-distance 1.25 (trained with 1.5)" in out
    assert "--max-agent-steps" not in out  # the options left alone are the trained ones, and not listed


def test_linked_options_come_together_and_other_training_scenes_are_named():
    from colman.config.settings import EvalSettings
    from colman.evaluation.trained_task import trained_task

    trained = TrainSettings(task=TRAINED.replace(target="Television,Safe"))
    settings, lines = trained_task(
        EvalSettings(task=TaskConfig(target_split="unseen")), trained, {"task": {"target_split"}}
    )
    assert settings.task.target_split == "unseen" and settings.task.target == "Television"  # not the trained list
    assert settings.task.max_start_steps == 3 and "not as trained: --target-split unseen (trained with given)" in lines
    assert lines[-1].startswith("trained on FloorPlan201; scoring the val scenes (FloorPlan221-FloorPlan225, rooms")
    assert "--scenes FloorPlan201" in lines[-1]
    _, lines = trained_task(EvalSettings(), TrainSettings(task=TaskConfig(scene_type="static")))
    assert lines == []  # trained on the training scenes: nothing to say


def _counting(monkeypatch):
    """Record every torch.load (its file and weights_only) and every model build for the rest of the test."""
    reads, builds = [], []
    load, build = torch.load, Problem.build_model

    def counting_load(f, *args, **kwargs):
        reads.append((str(f), kwargs.get("weights_only")))
        return load(f, *args, **kwargs)

    def counting_build(self):
        builds.append(self.name)
        return build(self)

    monkeypatch.setattr(torch, "load", counting_load)
    monkeypatch.setattr(Problem, "build_model", counting_build)
    return reads, builds


def test_an_eval_reads_the_checkpoint_once_and_builds_its_model_once(tmp_path, capsys, monkeypatch):
    from colman.config.settings import EvalSettings
    from colman.evaluation.agents import make_agent

    _checkpoint(tmp_path)
    path = str(tmp_path / "runs" / "easy" / "checkpoints" / "last.pt")
    reads, builds = _counting(monkeypatch)
    out, _, _, rows = _eval(tmp_path, capsys, "once")
    assert len(rows) == 2 and "checkpoint" in out
    assert reads == [(path, True)] and builds == ["furnlift"]
    # what each --workers process does (colman.evaluation.evaluator's worker start-up): its own read and build
    reads.clear(), builds.clear()
    agent = make_agent("checkpoint", EvalSettings().replace(eval=EvalSettings().eval.replace(checkpoint=path)))
    assert agent.name == "easy-ep0000001" and reads == [(path, True)] and builds == ["furnlift"]


def test_workers_score_a_checkpoint_as_the_serial_mode_does(tmp_path, capsys):
    _checkpoint(tmp_path)  # 11 episodes: more than one chunk of 10, so two worker processes share them
    *_, serial = _eval(tmp_path, capsys, "serial", "--episodes", "11")
    *_, parallel = _eval(tmp_path, capsys, "parallel", "--episodes", "11", "--workers", "2")
    assert len(serial) == 11 and parallel == serial
