"""scripts/gpu_check.sh (make gpu-check) here, before it meets a GPU: the dry run (--device cpu) runs every step at
tiny sizes and writes its JSON and table; the time limits add up to under 8 minutes; --device cuda on a machine
without one fails and says why; bad arguments get one line."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "gpu_check.sh"
STEPS = ["wheels", "env", "tests", "ceilings", "cnn", "cnn-amp", "clip", "report"]


def run(*args: str, timeout: int = 400) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHON": sys.executable}
    env.pop("PYTHONPATH", None)
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, env=env, timeout=timeout)


def probe_wheel(folder: Path) -> Path:
    """A pure-Python wheel made here (no network): what make gpu-wheels leaves in gpu-wheels/."""
    files = {"gpu_check_probe/__init__.py": b"VALUE = 1\n",
             "gpu_check_probe-1.0.dist-info/METADATA": b"Metadata-Version: 2.1\nName: gpu-check-probe\nVersion: 1.0\n",
             "gpu_check_probe-1.0.dist-info/WHEEL": b"Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\n"
                                                    b"Tag: py3-none-any\n"}  # fmt: skip
    record = [f"{name},sha256={base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b'=').decode()},"
              f"{len(data)}" for name, data in files.items()]  # fmt: skip
    files["gpu_check_probe-1.0.dist-info/RECORD"] = ("\n".join([*record, "gpu_check_probe-1.0.dist-info/RECORD,,"])
                                                     + "\n").encode()  # fmt: skip
    folder.mkdir()
    path = folder / "gpu_check_probe-1.0-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as z:
        for name, data in files.items():
            z.writestr(name, data)
    return path


@pytest.mark.skipif(shutil.which("timeout") is None, reason="the script needs coreutils' timeout")
def test_the_dry_run_runs_every_step_and_writes_its_json_and_table(tmp_path: Path) -> None:
    probe_wheel(tmp_path / "wheels")
    out = tmp_path / "check"
    proc = run("--device", "cpu", "--out", str(out), "--wheels", str(tmp_path / "wheels"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "gpu-check.json").read_text())
    assert result["device"] == "cpu"

    # the budget: every step has its own limit, and they add up (with the kill grace) to under 8 minutes
    steps = {s["name"]: s for s in result["steps"]}
    assert list(steps) == STEPS
    budget = result["budget"]
    assert budget["limits_s"] == sum(s["limit_s"] for s in steps.values())
    assert budget["worst_case_s"] == budget["limits_s"] + budget["kill_grace_s"] * len(STEPS) < 480
    assert f"= {budget['limits_s']} s, {budget['worst_case_s']} s with" in proc.stdout  # printed before it starts
    assert all(s["status"] == "ok" for n, s in steps.items() if n != "report"), steps
    assert all(s["seconds"] <= s["limit_s"] for n, s in steps.items() if n != "report")
    assert "gpu_check_probe-1.0" in result["env"]["wheel_packages"]  # installed by the wheels step, on the path

    # the CUDA tests: collected, skipping here for want of a GPU (the launcher test checks its CPU side)
    tests = result["cuda_tests"]
    assert tests["ok"] and tests["failed"] == tests["errors"] == 0 and tests["passed"] >= 1
    outcomes = {t["test"].split("::")[-1]: t["outcome"] for t in tests["tests"]}
    assert outcomes["test_cuda_path_trains_on_the_gpu[True]"] == "skipped"
    assert outcomes["test_a_cuda_run_resumes_on_the_cpu_and_back_and_evaluates"] == "skipped"

    # every trained run measured, beside its ceiling, with the hours 100k episodes would take
    runs = [(r["experiment"], r["samplers"], r["amp"]) for r in result["train"]]
    assert runs == [("CNN-D", 0, False), ("CNN-D", 1, False), ("CNN-D", 0, True), ("CNN-D", 1, True),
                    ("CLIP-D-WT", 0, False)]  # fmt: skip
    for r in result["train"]:
        assert r["agent_steps_per_s"] > 0 and r["ceiling_agent_steps_per_s"] > 0 and r["rollouts_counted"] == 1, r
        hours = 100_000 * 500 / r["agent_steps_per_s"] / 3600
        assert r["hours_100k_episodes_at_500_agent_steps"] == pytest.approx(hours)
        assert r["gpu_utilisation_pct"] is None and r["setting"]["scene_type"] == "static"
    assert {(c["experiment"], c["amp"]) for c in result["ceilings"]} == {("CNN-D", False), ("CNN-D", True),
                                                                         ("CLIP-D-WT", False)}  # fmt: skip
    assert result["goal"]["met"] is None and "dry run" in result["goal"]["verdict"]

    table = (out / "gpu-check.md").read_text()
    assert "CUDA tests: " in table and ": ok (dry run" in table
    assert sum(line.startswith(("| CNN-D |", "| CLIP-D-WT |")) for line in table.splitlines()) == 5
    assert "Time limits: " in table and (out / "gpu-check.log").stat().st_size > 0


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU: the check would run for real")
def test_the_cuda_check_without_a_gpu_fails_and_says_why(tmp_path: Path) -> None:
    out = tmp_path / "check"
    proc = run("--device", "cuda", "--out", str(out), "--wheels", str(tmp_path / "none"), timeout=300)
    assert proc.returncode == 1
    assert f"no wheels in {tmp_path / 'none'}/: using the packages this Python has" in proc.stdout
    assert "torch sees no CUDA device" in proc.stdout + proc.stderr
    result = json.loads((out / "gpu-check.json").read_text())
    assert [s["status"] for s in result["steps"]][:2] == ["skipped", "failed (exit 1)"]
    assert not result["cuda_tests"]["ok"] and "skipped on the GPU machine" in result["cuda_tests"]["why"]
    assert result["train"] == [] and result["goal"]["met"] is None
    assert "NOT OK" in (out / "gpu-check.md").read_text()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--device", "tpu"], "--device tpu: use cuda"),
        (["--bogus"], "unknown argument '--bogus'"),
        (["--out"], "--out needs a value"),
    ],
)
def test_bad_arguments_get_one_line(args: list[str], words: str) -> None:
    proc = run(*args, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and proc.stdout == "" and len(lines) == 1
    assert lines[0].startswith("gpu_check: error: ") and words in lines[0]


def test_an_existing_result_folder_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "check").mkdir()
    (tmp_path / "check" / "gpu-check.json").write_text("{}")
    proc = run("--device", "cpu", "--out", str(tmp_path / "check"), timeout=60)
    assert proc.returncode == 2 and "already exists; choose another --out" in proc.stderr
    assert (tmp_path / "check" / "gpu-check.json").read_text() == "{}"


@pytest.mark.skipif(
    shutil.which("shellcheck") is None, reason="shellcheck is not installed (apt-get install shellcheck)"
)
def test_the_script_passes_shellcheck() -> None:
    proc = subprocess.run(["shellcheck", "-s", "bash", str(SCRIPT)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout
