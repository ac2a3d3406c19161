"""What a study says while it works: ``status`` counts the episodes of the run training now and estimates the
time left from the rates measured, and a Ctrl-C of ``study run`` says one way to continue: the same command."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from colman.cli.app import main
from colman.study.runner import final_checkpoint
from colman.tracking.lock import run_lock

SPEC = """
[study]
title = "two runs"
episodes = 3000

[eval]
splits = ["val"]
episodes = 1
scenes = { val = "FloorPlan221" }
baselines = []

[[run]]
name = "sync"

[[run]]
name = "marginal"
"""


def _rows(run_dir: Path, t0: float, episodes: int, seconds: float) -> None:
    """A training log: the job's start row, then a train row every 10 episodes at a steady rate."""
    run_dir.mkdir(parents=True)
    rows = [{"step": 0, "time": t0, "event": "start", "perf/workers": 2.0}]
    rows += [{"step": n, "time": t0 + seconds * n / episodes, "window": 10, "train/success": 0.5}
             for n in range(10, episodes + 1, 10)]  # fmt: skip
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_status_counts_the_running_run_and_estimates_the_time_left(tmp_path, capsys):
    spec, out = tmp_path / "two", tmp_path / "out"
    spec.mkdir()
    (spec / "study.toml").write_text(SPEC)
    now = time.time()
    _rows(out / "runs" / "sync", now - 5000, 3000, 2000.0)  # finished at 1.5 episodes/s
    (out / "runs" / "sync" / "checkpoints").mkdir()
    (out / "runs" / "sync" / "checkpoints" / "ep0003000.pt").write_bytes(b"")
    _rows(out / "runs" / "marginal", now - 300, 450, 300.0)  # training now, no checkpoint yet
    capsys.readouterr()
    with run_lock(out / "runs" / "marginal", "train"):  # as the training job holds it
        assert main(["study", "status", str(spec), "--out", str(out)]) == 0
    status = capsys.readouterr().out
    line = next(x for x in status.splitlines() if "train  marginal" in x)
    assert line.startswith("running") and "450 of 3000 episodes" in line, status
    assert "1.5 episodes/s" in line and "28 min 20 s left" in line, line  # 2550 episodes at 1.5 per s
    assert "study: about 28 min 20 s left" in status and "and 2 evaluations" in status, status

    capsys.readouterr()
    assert main(["study", "status", str(spec), "--out", str(out)]) == 0  # nobody holds it: stopped before a checkpoint
    line = next(x for x in capsys.readouterr().out.splitlines() if "train  marginal" in x)
    assert line.startswith("todo") and "0 of 3000 episodes" in line, line  # (the rerun starts it again)


STUDY = """
[study]
episodes = 100000

[eval]
splits = ["val"]
episodes = 1
baselines = []

[[run]]
name = "sync"
config = "run.toml"
"""

RUN = """
[task]
scenes = "FloorPlan201"
scene_type = "static"
max_agent_steps = 8

[train]
serial = true
checkpoint_every = 1
val_every = 0

[emissions]
emissions = false
"""


def test_ctrl_c_of_a_study_says_one_way_to_continue(tmp_path):
    spec, out = tmp_path / "tiny", tmp_path / "out"
    spec.mkdir()
    (spec / "study.toml").write_text(STUDY)
    (spec / "run.toml").write_text(RUN)
    cmd = [sys.executable, "-m", "colman.cli.app", "study", "run", str(spec), "--out", str(out)]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 300
        while final_checkpoint(out, "sync")[0] < 1:
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read().decode()[-2000:]
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole foreground group
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    lines = err.decode().splitlines()
    ways = [x for x in lines if "continue" in x or "--resume" in x]
    assert ways == [f"interrupted: what was written so far is kept; continue with the same command: colman study "
                    f"run {spec} --out {out} (finished runs are kept, stopped ones resume)"], lines  # fmt: skip
