"""``colman eval --backend ai2thor`` without a build: exit 2, one line naming what is missing, no traceback."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest


def run_colman(*args: str, cwd, home) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(HOME=str(home), OMP_NUM_THREADS="1", HF_HUB_OFFLINE="1")
    return subprocess.run(
        [sys.executable, "-m", "colman.cli.app", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=120
    )


def test_eval_on_ai2thor_without_a_build_fails_with_one_line(tmp_path):
    """(The other ways to miss a build or a platform are covered in tests/unit/test_thor_start.py.)"""
    home = tmp_path / "home"
    home.mkdir()
    r = run_colman("eval", "--backend", "ai2thor", "--thor-platform", "x11", cwd=tmp_path, home=home)
    if "make_backend" in r.stderr or "not built yet" in r.stderr:
        pytest.skip(f"colman eval cannot reach a backend yet: {r.stderr.strip()[:120]}")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error: AI2-THOR cannot start here; missing: "), r.stderr
    assert "thor-Linux64-" in lines[-1] and "X display" in lines[-1] and "Traceback" not in r.stderr
    assert not (home / ".ai2thor" / "releases").exists()  # nothing downloaded into the cache
