"""A validation round that a stop cut short (Ctrl-C during it, or between its checkpoint and it) is run first when
the run resumes: every validation point of the schedule exists, whichever trainer resumes it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import colman.rl.episode_loop
from colman.cli.app import main
from colman.tracking.logger import read_metrics


def _base(tmp_path: Path) -> list[str]:
    cfg = tmp_path / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\n')
    return ["train", "--config", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--val-every", "10",
            "--val-episodes", "2", "--checkpoint-every", "5", "--log-every", "5", "--no-emissions", "--no-progress"]  # fmt: skip


def _val_steps(run: Path) -> list[int]:
    return [int(r["step"]) for r in read_metrics(run) if "val/success" in r]


def test_ctrl_c_during_a_validation_round_runs_it_first_on_resume(tmp_path, monkeypatch, capsys):
    base = _base(tmp_path)
    real, calls = colman.rl.episode_loop.run_episodes, []

    def ctrl_c_in_the_second_round(*args, **kwargs):
        calls.append(kwargs.get("seed"))
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C while the round at episode 20 plays its episodes
        return real(*args, **kwargs)

    monkeypatch.setattr(colman.rl.episode_loop, "run_episodes", ctrl_c_in_the_second_round)
    assert main([*base, "--serial", "--name", "v", "--episodes", "40"]) == 130
    run = tmp_path / "runs" / "v"
    assert _val_steps(run) == [10]  # the round at 20 was lost with the stop
    monkeypatch.setattr(colman.rl.episode_loop, "run_episodes", real)
    capsys.readouterr()
    assert main([*base, "--serial", "--resume", "v", "--episodes", "40"]) == 0
    assert _val_steps(run) == [10, 20, 30, 40]  # 4 of 4
    assert "validation round at episode 20" in capsys.readouterr().err


@pytest.mark.parametrize("trainer", [["--serial"], ["--workers", "1"]])
def test_a_round_the_stop_left_unlogged_runs_first_whichever_trainer_resumes(tmp_path, trainer):
    base = _base(tmp_path)
    assert main([*base, "--serial", "--name", "v", "--episodes", "20"]) == 0
    run = tmp_path / "runs" / "v"
    rows = (run / "metrics.jsonl").read_text().splitlines()
    kept = [r for r in rows if not ("val/success" in r and json.loads(r)["step"] == 20)]
    (run / "metrics.jsonl").write_text("".join(r + "\n" for r in kept))  # stopped between the checkpoint and the round
    assert _val_steps(run) == [10]
    assert main([*base, *trainer, "--resume", "v", "--episodes", "30"]) == 0
    assert _val_steps(run) == [10, 20, 30]
