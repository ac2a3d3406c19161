"""One writer per run (tracking/lock.py): a second writer is refused, a dead or reused holder is not."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys

import pytest

from colman.config import RunConfig
from colman.tracking.lock import RUN_LOCK, LockHeldError, hold, process_start
from colman.tracking.run import open_run

_HOLDER = """
import sys, time
from colman.config import RunConfig
from colman.tracking.run import open_run
with open_run("train", {"run": RunConfig(name="r", runs_dir=sys.argv[1])}, resume=True, tensorboard=False):
    print("holding", flush=True)
    time.sleep(120)
"""


def _configs(tmp_path):
    return {"run": RunConfig(name="r", runs_dir=str(tmp_path / "runs"))}


def test_a_second_writer_is_refused_and_a_killed_ones_lock_is_not(tmp_path):
    with open_run("train", _configs(tmp_path), tensorboard=False):
        pass
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(tmp_path / "runs")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "holding"
        before = (tmp_path / "runs" / "r" / "resumes.jsonl").read_text()
        with pytest.raises(LockHeldError) as e:
            with open_run("train", _configs(tmp_path), resume=True, tensorboard=False):
                pytest.fail("a second writer got the run")
        msg = str(e.value)
        assert "is being written by another colman process" in msg and f"pid {holder.pid} on " in msg
        assert "\n" not in msg
        assert (tmp_path / "runs" / "r" / "resumes.jsonl").read_text() == before  # refused before touching it
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
        # its lock file still names it, but the process is gone: the resume goes ahead
        assert json.loads((tmp_path / "runs" / "r" / RUN_LOCK).read_text())["pid"] == holder.pid
        with open_run("train", _configs(tmp_path), resume=True, tensorboard=False) as run:
            assert json.loads(run.path(RUN_LOCK).read_text())["pid"] == os.getpid()
        assert (tmp_path / "runs" / "r" / RUN_LOCK).read_text() == ""  # released
    finally:
        if holder.poll() is None:
            holder.kill()


def _record(path, pid, started):
    holder = {"pid": pid, "host": socket.gethostname(), "started": started, "since": "x", "command": "colman train"}
    path.write_text(json.dumps(holder))


def test_a_recorded_holder_decides_where_flock_is_not_honoured(tmp_path):
    lock = tmp_path / ".lock"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        # a live process with the recorded start time holds it, flock or not
        _record(lock, sleeper.pid, process_start(sleeper.pid))
        with pytest.raises(LockHeldError, match=rf"busy \(pid {sleeper.pid} on .*: colman train\); fix"):
            with hold(lock, subject="busy", fix="fix"):
                pass
        # the same pid with another start time is a reused pid: stale
        _record(lock, sleeper.pid, "1")
        with hold(lock, subject="busy", fix="fix") as me:
            assert me.pid == os.getpid()
    finally:
        sleeper.kill()
        sleeper.wait()
    _record(lock, sleeper.pid, process_start(os.getpid()))  # a pid that is gone: stale
    with hold(lock, subject="busy", fix="fix"):
        pass


def test_collect_uses_the_same_lock_and_names_its_holder(tmp_path):
    from colman.config.collect import CollectConfig
    from colman.config.sim import SimConfig
    from colman.data.collect import collect_dataset

    out = tmp_path / "ds"
    out.mkdir()
    with hold(out / ".collect.lock", subject="s", fix="f"):
        cfg = CollectConfig(
            scenes="FloorPlan201,FloorPlan202,FloorPlan203",
            positions_per_scene=1,
            frame_size=32,
            serial=True,
            progress=False,
        )
        with pytest.raises(LockHeldError, match=rf"being collected by another colman collect \(pid {os.getpid()} "):
            collect_dataset(cfg, SimConfig(), seed=1, out=out, log=lambda s: None)
