"""A study's commands are part of it: a ``kill -9`` of ``colman study run`` takes its training command and that
command's workers with it, and the same ``colman study run`` then continues the run (no live holder is left)."""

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
from colman.tracking.lock import process_start

SPEC = """
[study]
title = "tiny"
episodes = {episodes}
common = "common.toml"

[eval]
splits = ["val"]
episodes = 1
scenes = {{ val = "FloorPlan221" }}
baselines = []

[[run]]
name = "sync"
"""

# the hogwild pool (one worker): the trainer has children of its own
COMMON = """
[task]
scenes = "FloorPlan201"
scene_type = "static"
max_agent_steps = 8

[train]
workers = 1
checkpoint_every = 1
log_every = 1
val_every = 0

[emissions]
emissions = false
"""


def study(tmp_path: Path, episodes: int) -> Path:
    d = tmp_path / "tiny"
    d.mkdir(exist_ok=True)
    (d / "study.toml").write_text(SPEC.format(episodes=episodes))
    (d / "common.toml").write_text(COMMON)
    return d


def _stat(pid: int) -> tuple[int, str] | None:
    """(parent pid, state) of a process, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[-1].split()
    return int(fields[1]), fields[0]


def descendants(root: int) -> dict[int, str | None]:
    """{pid: start time} of every living process below ``root``."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None and st[1] != "Z":
            parents[int(entry.name)] = st[0]
    found, frontier = {}, [root]
    while frontier:
        pid = frontier.pop()
        for child, parent in parents.items():
            if parent == pid and child not in found:
                found[child] = process_start(child)
                frontier.append(child)
    return found


def alive(procs: dict[int, str | None]) -> list[int]:
    """The processes of ``procs`` still running (the same start time: not a reused pid; a zombie is dead)."""
    return [p for p, t in procs.items() if (st := _stat(p)) is not None and st[1] != "Z" and process_start(p) == t]


def naming(text: str) -> list[int]:
    """Living processes whose command line names ``text``."""
    out = []
    for entry in Path("/proc").iterdir():
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if entry.name.isdigit() and text in cmdline and (st := _stat(int(entry.name))) is not None and st[1] != "Z":
            out.append(int(entry.name))
    return out


def start_study(spec: Path, out: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "colman.cli.app", "study", "run", str(spec), "--out", str(out)]
    return subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def wait_training(proc: subprocess.Popen[bytes], out: Path, at_least: int = 3) -> dict[int, str | None]:
    """Wait until the run has a checkpoint and the study's tree holds the trainer and its pool; returns the tree."""
    deadline = time.monotonic() + 300
    while True:
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]  # type: ignore[union-attr]
        assert time.monotonic() < deadline, "the study's run never started training"
        tree = descendants(proc.pid)
        if final_checkpoint(out, "sync")[0] >= 1 and len(tree) >= at_least:
            return tree
        time.sleep(0.1)


def test_a_killed_study_takes_its_training_with_it_and_continues(tmp_path):
    spec, out = study(tmp_path, 400), tmp_path / "out"
    proc = start_study(spec, out)
    tree: dict[int, str | None] = {}
    try:
        tree = wait_training(proc, out)  # the train command, its worker, the pool's resource tracker
        os.kill(proc.pid, signal.SIGKILL)  # the study alone: no clean-up of any kind
        proc.wait()
        deadline = time.monotonic() + 5
        while (left := alive(tree)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert left == [], f"still running 5 s after the study was killed: {left}"
        assert naming(str(out)) == []
    finally:
        for pid in alive(tree):  # (orphans, if any: the test leaves none behind)
            os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    stopped_at, _ = final_checkpoint(out, "sync")
    assert 1 <= stopped_at < 400
    time.sleep(0.5)  # (before the fix an orphan still trains: its checkpoints would move on)
    stopped_at, _ = final_checkpoint(out, "sync")
    study(tmp_path, stopped_at + 2)  # a smaller budget: the same run continues to it
    assert main(["study", "run", str(spec), "--out", str(out)]) == 0
    assert final_checkpoint(out, "sync")[0] == stopped_at + 2
    resumes = [json.loads(line) for line in (out / "runs" / "sync" / "resumes.jsonl").read_text().splitlines()]
    assert len(resumes) == 1  # continued through colman train --resume, with nobody else holding the run


def test_a_run_another_live_process_writes_is_left_alone(tmp_path, capsys):
    """Two studies on one folder: the second says who holds the run and touches nothing (it would have moved a run
    without a checkpoint aside, under the job writing it)."""
    from colman.tracking.lock import run_lock

    spec, out = study(tmp_path, 4), tmp_path / "out"
    run = out / "runs" / "sync"
    run.mkdir(parents=True)
    (run / "metrics.jsonl").write_text('{"step": 0, "time": 0.0, "event": "start"}\n')
    capsys.readouterr()
    with run_lock(run, "train"):  # as the first study's training job holds it
        assert main(["study", "run", str(spec), "--out", str(out), "--in-process"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: run sync is being trained by") and f"pid {os.getpid()}" in err[0]
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["sync"] and not (out / "commands.jsonl").exists()


def _kill_alone_takes_the_workers(cmd: list[str], workers: int) -> None:
    """Start ``cmd`` (a colman command with worker processes), wait for its workers, ``kill -9`` the command alone,
    and assert that no process of its tree is left 5 s later."""
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    tree: dict[int, str | None] = {}
    try:
        deadline = time.monotonic() + 120
        while len(tree := descendants(proc.pid)) < workers:  # the workers (and the resource tracker)
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]  # type: ignore[union-attr]
            assert time.monotonic() < deadline, f"the workers never started: {tree}"
            time.sleep(0.1)
        time.sleep(1.0)  # the workers past their start-up, at work
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5
        while (left := alive(tree)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert left == [], f"still running 5 s after the command was killed: {left}"
    finally:
        for pid in alive(tree):
            os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_a_killed_collect_takes_its_workers_with_it(tmp_path):
    """(A study's collect step dies with the study; its workers used to outlive a kill -9 of the command.)"""
    cmd = [sys.executable, "-m", "colman.cli.app", "collect", "--scenes", "living-train", "--workers", "2",
           "--out", str(tmp_path / "data"), "--no-emissions", "--runs-dir", str(tmp_path / "runs")]  # fmt: skip
    _kill_alone_takes_the_workers(cmd, 2)


def test_a_killed_eval_takes_its_workers_with_it(tmp_path):
    cmd = [sys.executable, "-m", "colman.cli.app", "eval", "--agent", "random", "--scenes", "living-val",
           "--episodes", "200", "--workers", "2", "--no-emissions", "--runs-dir", str(tmp_path / "runs")]  # fmt: skip
    _kill_alone_takes_the_workers(cmd, 2)
