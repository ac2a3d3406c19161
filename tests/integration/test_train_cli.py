"""colman train / eval --checkpoint / --compare / --plot end to end: FurnLift smoke, bad input, kill -9, crashes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from colman.cli.app import main
from colman.rl.checkpoint import load_checkpoint
from colman.tracking.logger import read_metrics

TINY = [
    "--serial",
    "--scenes",
    "FloorPlan201",
    "--scene-type",
    "static",
    "--max-agent-steps",
    "24",
    "--no-emissions",
    "--no-progress",
]


def test_furnlift_train_resume_eval_smoke(tmp_path, capsys):
    runs = str(tmp_path / "runs")
    common = ["--runs-dir", runs, *TINY, "--checkpoint-every", "1", "--log-every", "1", "--val-every", "0"]
    assert main(["train", "--name", "smoke", "--episodes", "2", *common]) == 0
    ck = load_checkpoint(tmp_path / "runs" / "smoke")
    assert ck["counters"]["episodes"] == 2 and ck["configs"]["model"]["head"] == "sync"
    assert main(["train", "--resume", "smoke", "--episodes", "3", *common]) == 0
    ck = load_checkpoint(tmp_path / "runs" / "smoke")
    assert ck["counters"]["episodes"] == 3
    steps = [r["step"] for r in read_metrics(tmp_path / "runs" / "smoke") if "train/success" in r]
    assert steps == [1, 2, 3]  # the resumed run continues the episode count
    names = sorted(p.name for p in (tmp_path / "runs" / "smoke" / "checkpoints").iterdir())
    assert names == ["ep0000001.pt", "ep0000002.pt", "ep0000003.pt", "last.pt"]
    ev_args = ["eval", "--checkpoint", str(tmp_path / "runs" / "smoke" / "checkpoints" / "ep0000003.pt"),
               "--split", "val", "--scenes", "FloorPlan221", "--episodes", "1", "--runs-dir", runs, "--no-emissions"]  # fmt: skip
    # scored on the scene type it was trained on (static) by default; 2 episodes, so that there is an interval
    assert main([*ev_args, "--episodes", "2", "--name", "ev"]) == 0
    res = json.loads((tmp_path / "runs" / "ev" / "results.json").read_text())
    assert res["episodes"] == 2 and "checkpoint" in res["agent"] and res["scene_type"] == "static"
    assert main([*ev_args, "--name", "ev-d", "--scene-type", "dynamic"]) == 0  # or on the other kind, if asked
    assert json.loads((tmp_path / "runs" / "ev-d" / "results.json").read_text())["scene_type"] == "dynamic"
    figs = tmp_path / "figs"
    assert main(["eval", "--compare", "smoke", "ev", "--plot", str(figs), "--runs-dir", runs]) == 0
    from colman.evaluation.compare import compare_runs

    rows = compare_runs(["smoke", "ev"], runs)
    assert [r["source"] for r in rows] == ["train @ 3 ep", "eval custom (2 ep)"]
    assert rows[1]["success"][1] is not None  # eval rows carry their 95% CI
    one = json.loads((tmp_path / "runs" / "ev-d" / "results.json").read_text())["summary"]["all"]["success"]
    assert one["ci"] is None  # one episode: no interval (it was 0.0)
    assert all((figs / f"fig{i}.png").read_bytes()[:4] == b"\x89PNG" for i in (5, 6, 7))


def _one_line_error(args, capsys):
    capsys.readouterr()
    code = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def test_bad_resume_inputs_exit_2_and_write_nothing(tmp_path, capsys):
    runs = tmp_path / "runs"
    code, err = _one_line_error(["train", "--resume", "nope", "--runs-dir", str(runs), "--no-emissions"], capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith("error:") and not runs.exists()
    toy = tmp_path / "toy.toml"
    toy.write_text('[train]\nproblem = "toy"\n')
    args = ["train", "--config", str(toy), "--runs-dir", str(runs), "--name", "t", "--serial", "--no-emissions"]
    assert main([*args, "--episodes", "3", "--no-progress"]) == 0
    before = {p.name: p.read_bytes() for p in (runs / "t" / "checkpoints").iterdir()}
    code, err = _one_line_error(
        ["train", "--resume", "t", "--runs-dir", str(runs), "--lr", "0.5", "--no-emissions"], capsys
    )
    assert code == 2 and len(err) == 1 and "cannot change train.lr" in err[0]
    assert {p.name: p.read_bytes() for p in (runs / "t" / "checkpoints").iterdir()} == before
    code, err = _one_line_error(["eval", "--checkpoint", str(tmp_path / "missing.pt"), "--runs-dir", str(runs)], capsys)
    assert code == 2 and len(err) == 1 and "does not exist" in err[0]


def _toy_cmd(runs: Path, *extra: str) -> list[str]:
    cfg = runs.parent / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\nlr = 0.001\n')
    return [sys.executable, "-m", "colman.cli.app", "train", "--config", str(cfg), "--runs-dir", str(runs),
            "--name", "k", "--workers", "2", "--val-every", "0", "--no-emissions", "--no-progress", *extra]  # fmt: skip


BATCHED = ["--trainer", "batched", "--envs", "3", "--rollout", "6", "--device", "cpu"]


@pytest.mark.parametrize("threads", ["0", "1"])
def test_the_console_script_gives_the_batched_learner_its_threads(tmp_path, threads):
    """The console script pins its processes to one thread; the batched learner takes every CPU (--threads 0)."""
    runs = tmp_path / "runs"
    cmd = _toy_cmd(runs, "--episodes", "6", *BATCHED, "--samplers", "0", "--threads", threads)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    want = len(os.sched_getaffinity(0)) if threads == "0" else 1
    assert f"0 sampler processes, torch threads {want}" in r.stderr


@pytest.mark.parametrize("mode", ["hogwild", "batched"])
def test_kill_9_then_resume_continues_from_the_last_checkpoint(tmp_path, mode):
    runs = tmp_path / "runs"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    how = BATCHED if mode == "batched" else []
    proc = subprocess.Popen(_toy_cmd(runs, "--episodes", "100000", "--checkpoint-every", "10", *how), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    last = runs / "k" / "checkpoints" / "last.pt"
    deadline = time.time() + 240
    while time.time() < deadline:  # wait for the second checkpoint, then kill the trainer outright
        if len(list((runs / "k" / "checkpoints").glob("ep*.pt"))) >= 2 if last.parent.is_dir() else False:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    for p in (runs / "k" / "checkpoints").iterdir():  # never a torn file: every checkpoint loads
        if p.name.startswith(".") and p.suffix == ".tmp":
            continue  # the killed writer's temporary file (the target it was replacing is intact); resume removes it
        assert p.suffix == ".pt", p
        load_checkpoint(p)
    at_kill = load_checkpoint(last)["counters"]["episodes"]
    # the counters at the moment of writing: in a hogwild pool another worker may have finished an episode since
    # the one that made the count a multiple of 10 was reported
    assert at_kill >= 20
    time.sleep(3)  # the orphaned workers notice their parent is gone and exit
    cmd = [a for a in _toy_cmd(runs) if a not in ("--name", "k")] + [
        "--resume",
        "k",
        "--episodes",
        str(at_kill + 30),
    ]  # the run's own configs (its trainer too) are kept
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"resuming {runs / 'k'} at episode {at_kill}" in " ".join(r.stderr.split())
    assert load_checkpoint(last)["counters"]["episodes"] == at_kill + 30
    assert load_checkpoint(last)["configs"]["train"]["trainer"] == mode
    assert not list((runs / "k").rglob(".*.tmp")), "resume left a killed writer's temporary file behind"


@pytest.mark.parametrize("head", ["marginal", "central"])
def test_other_heads_train(tmp_path, head):
    runs = str(tmp_path / "runs")
    assert main(["train", "--name", head, "--head", head, "--episodes", "1", "--runs-dir", runs, *TINY]) == 0
    assert load_checkpoint(Path(runs) / head)["configs"]["model"]["head"] == head


def test_a_goal_conditioned_policy_trains_on_seen_and_is_scored_on_unseen_classes(tmp_path):
    runs = str(tmp_path / "runs")
    args = ["--runs-dir", runs, *TINY, "--goal-embedding", "learned", "--target-split", "seen"]
    assert main(["train", "--name", "goal", "--episodes", "2", *args]) == 0
    ck = load_checkpoint(Path(runs) / "goal")
    assert ck["configs"]["model"]["goal_embedding"] == "learned" and ck["configs"]["task"]["target_split"] == "seen"
    ev = ["eval", "--checkpoint", str(Path(runs) / "goal"), "--scenes", "FloorPlan221", "--episodes", "3",
          "--scene-type", "dynamic", "--target-split", "unseen", "--runs-dir", runs, "--no-emissions"]  # fmt: skip
    assert main([*ev, "--name", "ev-unseen"]) == 0
    res = json.loads((Path(runs) / "ev-unseen" / "results.json").read_text())
    assert res["target_split"] == "unseen" and res["episodes"] == 3
    from colman.classes import UNSEEN_TARGETS

    assert res["targets"] and set(res["targets"]) <= set(UNSEEN_TARGETS)
    rows = [json.loads(x) for x in (Path(runs) / "ev-unseen" / "episodes.jsonl").read_text().splitlines()]
    assert {r["target"] for r in rows} == set(res["targets"])
    if len(res["targets"]) > 1:
        assert set(res["by_target"]) == set(res["targets"])
