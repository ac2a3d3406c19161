"""``colman eval`` end to end on the embedded simulator: outputs, expert and random agents, bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from colman.cli.app import main


def run_eval(tmp_path, *args: str) -> int:
    return main(["eval", "--no-emissions", "--runs-dir", str(tmp_path / "runs"), "--episodes-dir",
                 str(tmp_path / "cache"), *args])  # fmt: skip


def test_expert_on_val_writes_results_and_lifts_every_time(tmp_path, capsys):
    assert run_eval(tmp_path, "--agent", "expert", "--split", "val", "--episodes", "2", "--name", "ex") == 0
    out = capsys.readouterr().out
    assert "MD-SPL" in out and "hard" in out
    run = tmp_path / "runs" / "ex"
    res = json.loads((run / "results.json").read_text())
    assert res["episodes"] == 10 and res["scenes"] == [f"FloorPlan{i}" for i in range(221, 226)]
    assert res["summary"]["all"]["success"]["mean"] == 1.0
    rows = [json.loads(x) for x in (run / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 10 and all(
        r["optimal_agent_steps"] <= r["ep_length"] <= r["optimal_agent_steps"] + 4 for r in rows
    )
    assert sum(r["ep_length"] == r["optimal_agent_steps"] for r in rows) >= 9  # BFS optimum (rare blocking aside)
    csv = (run / "results.csv").read_text().splitlines()
    assert csv[0] == "bin,metric,n,mean,ci95" and any(r.startswith("all,md_spl,10,") for r in csv)
    assert (run / "episodes.json").is_file() and (run / "config.json").is_file()
    assert any("eval/success" in x for x in (run / "metrics.jsonl").read_text().splitlines())


def test_random_agent_rarely_succeeds_and_replays_from_a_file(tmp_path):
    assert run_eval(tmp_path, "--agent", "random", "--scenes", "FloorPlan226", "--episodes", "3", "--name", "r1") == 0
    res = json.loads((tmp_path / "runs" / "r1" / "results.json").read_text())
    assert res["summary"]["all"]["success"]["mean"] <= 1 / 3
    assert res["summary"]["all"]["ep_length"]["mean"] > 300
    file = str(tmp_path / "runs" / "r1" / "episodes.json")
    assert run_eval(tmp_path, "--agent", "random", "--episodes-file", file, "--name", "r2") == 0
    a = (tmp_path / "runs" / "r1" / "episodes.jsonl").read_text()
    b = (tmp_path / "runs" / "r2" / "episodes.jsonl").read_text()
    assert a == b  # same episodes, same per-episode seeds: the same numbers


def test_workers_give_the_serial_records(tmp_path):
    from colman.config import RunConfig, SimConfig, TaskConfig
    from colman.evaluation.evaluator import evaluate
    from colman.tasks.env import FurnLiftEnv
    from colman.tasks.episode_sets import fixed_episodes

    sim, task = SimConfig(size=16), TaskConfig(scenes="FloorPlan227")
    env = FurnLiftEnv(sim, task, frames=False)
    eps, _ = fixed_episodes(env.task, ["FloorPlan227"], 4, cache_dir=tmp_path)
    env.close()
    configs = {"run": RunConfig(seed=3)}
    serial = evaluate("random", eps, sim, task, configs=configs)
    parallel = evaluate("random", eps, sim, task, configs=configs, workers=2, chunk=2)
    assert parallel == serial


def _cli(tmp_path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HOME": str(tmp_path)}
    return subprocess.run([sys.executable, "-m", "colman.cli.app", "eval", "--no-emissions", *args],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)  # fmt: skip


@pytest.mark.parametrize(
    "args, words",
    [
        (["--scenes", "FloorPlan999"], "unknown scene"),
        (["--agent", "checkpoint"], "--checkpoint"),
        (["--split", "train"], "train"),
        (["--episodes", "0"], "minimum"),
        (["--episodes-file", "nope.json"], "does not exist"),
        (["--episodes-dir", "notes.txt"], "is a file"),
        (["--episodes-dir", "notes.txt/sets"], "is a file"),
        (["--scenes", "FloorPlan221", "--episodes", "1", "--min-pickup-distance", "60"], "--min-pickup-distance"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, words):
    (tmp_path / "notes.txt").write_text("mine")
    r = _cli(tmp_path, *args)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr and words in r.stderr
    assert not (tmp_path / "runs").exists()


def test_an_existing_run_is_not_overwritten(tmp_path):
    run = tmp_path / "runs" / "taken"
    run.mkdir(parents=True)
    (run / "results.json").write_text("keep me")
    r = _cli(tmp_path, "--name", "taken", "--episodes", "1", "--scenes", "FloorPlan221")
    assert r.returncode == 2 and "already exists" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "--resume" not in r.stderr and "another --name" in r.stderr  # eval has no --resume to suggest
    assert (run / "results.json").read_text() == "keep me" and sorted(p.name for p in run.iterdir()) == ["results.json"]
