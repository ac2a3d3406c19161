"""``scripts/thor_first_run.py``, the first-run checklist of docs/ai2thor.md, end to end against the FIFO stand-in.

The stand-in is not AI2-THOR: this shows that the script runs every check and reports what it saw, so that its
first run on a real build tells everything at once; what the numbers will be there, only that run can tell.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "thor_first_run.py"
FAKE = Path(__file__).with_name("thor_fake_unity.py")
CHECKS = ["start", "furnlift-static", "furnlift-dynamic", "collect", "crash"]


def launcher(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def run_script(tmp_path: Path, exe: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "HOME": str(tmp_path), "COLMAN_FAKE_THOR_ACTIONS": "", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(SCRIPT), "--thor-build", str(exe), "--no-preflight", "--size", "48", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=280)


@pytest.mark.timeout(300)
def test_every_check_runs_and_passes_on_the_stand_in(tmp_path):
    exe = launcher(tmp_path / "fake-unity", f'exec "{sys.executable}" "{FAKE}" "$@"')
    r = run_script(tmp_path, exe, "--json", str(tmp_path / "report.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    lines = [line for line in r.stdout.splitlines() if line.startswith("check ")]
    assert [line.split(":")[0][len("check ") :] for line in lines] == CHECKS
    assert all(": ok (" in line for line in lines), r.stdout
    report = {c["name"]: c for c in json.loads((tmp_path / "report.json").read_text())["checks"]}
    assert report["start"]["data"]["agents"] == 2 and report["start"]["data"]["frame"] == [48, 48, 3]
    for kind in ("static", "dynamic"):
        lift = report[f"furnlift-{kind}"]["data"]
        assert lift["lifted"] and lift["tv_y_after_lift"] == pytest.approx(lift["tv_y_before"] + 1.0)
        assert lift["tv_y_next_steps"] == [lift["tv_y_after_lift"]] * 5 and lift["held"]
    assert report["collect"]["data"]["frames"] == 24 and report["collect"]["data"]["rotate_step"] == 30
    assert "killed by SIGKILL" in report["crash"]["data"]["message"]


def test_a_build_that_cannot_start_fails_every_check_with_one_line_each(tmp_path):
    exe = launcher(tmp_path / "crashing-unity", "exit 3")
    r = run_script(tmp_path, exe)
    assert r.returncode == 1 and "Traceback" not in r.stdout + r.stderr
    lines = [line for line in r.stdout.splitlines() if line.startswith("check ")]
    assert [line.split(":")[0] for line in lines] == ["check start", "check collect", "check crash"]
    assert all(": FAIL (" in line and "exited with code 3" in line for line in lines), r.stdout
    assert r.stdout.splitlines()[-1] == "0 of 3 checks passed; failed: start, collect, crash"


def test_bad_options_exit_2_with_one_line(tmp_path):
    r = run_script(tmp_path, tmp_path / "nothing", "--size", "5")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1
