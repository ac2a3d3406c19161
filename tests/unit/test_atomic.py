"""Atomic writes: a writer killed mid-write leaves the old file or nothing, never a partial file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import torch

from colman.tracking.atomic import atomic_torch_save, atomic_write_bytes, atomic_write_json

WRITER = r"""
import sys, time
from colman.tracking.atomic import atomic_open
with atomic_open(sys.argv[1], "wb") as fh:
    for i in range(10_000):
        fh.write(b"x" * 65536)
        fh.flush()
        if i == 5:
            print("writing", flush=True)
        time.sleep(0.001)
"""


def _kill_mid_write(target):
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def test_killed_writer_leaves_old_content(tmp_path):
    target = tmp_path / "checkpoint.pt"
    atomic_write_bytes(target, b"old checkpoint")
    _kill_mid_write(target)
    assert target.read_bytes() == b"old checkpoint"


def test_killed_writer_leaves_no_file(tmp_path):
    target = tmp_path / "new.bin"
    _kill_mid_write(target)
    assert not target.exists()


def test_failed_write_cleans_up(tmp_path):
    target = tmp_path / "x.json"
    try:
        atomic_write_json(target, {"bad": object()})
    except TypeError:
        pass
    assert not target.exists() and list(tmp_path.iterdir()) == []


def test_torch_round_trip_weights_only(tmp_path):
    state = {"w": torch.arange(6.0).reshape(2, 3), "episodes": 7, "config": {"encoder": "cnn"}}
    atomic_torch_save(state, tmp_path / "c.pt")
    back = torch.load(tmp_path / "c.pt", weights_only=True)
    assert torch.equal(back["w"], state["w"]) and back["episodes"] == 7 and back["config"] == {"encoder": "cnn"}


def test_permissions_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "a.bin", b"x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.bin").stat().st_mode & 0o777 == 0o644


def test_json_is_strict_non_finite_numbers_are_null(tmp_path):
    import json
    import math

    import numpy as np

    target = tmp_path / "r.json"
    atomic_write_json(target, {"mean": math.nan, "bins": [1.5, math.inf, {"ci": -math.inf}], "n": np.float32("nan"),
                               "arr": np.array([0.25, np.nan]), "ok": 2, "s": "nan"})  # fmt: skip
    text = target.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"mean": None, "bins": [1.5, None, {"ci": None}], "n": None, "arr": [0.25, None],
                                "ok": 2, "s": "nan"}  # fmt: skip
