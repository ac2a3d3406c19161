"""Emissions of real jobs: a real CodeCarbon tracker around a few seconds of real torch matmuls.

Each job runs in a subprocess (so it can be interrupted and killed) under a ``sys.addaudithook`` that records, and
refuses, every attempt to resolve a name or open a connection: the network is unreachable for the job, and the
test checks that nothing even tried.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from colman.cli.app import main
from colman.config import EmissionsConfig, ModelConfig, RunConfig, TaskConfig
from colman.tracking.emissions import EMISSIONS_CSV, EMISSIONS_META
from colman.tracking.run import open_run

# What CodeCarbon 3.x writes (the report reads the first six).
EXPECTED_COLUMNS = {
    "duration", "emissions", "energy_consumed", "cpu_energy", "gpu_energy", "ram_energy", "timestamp",
    "project_name", "run_id", "emissions_rate", "cpu_power", "gpu_power", "ram_power", "country_name",
    "country_iso_code", "codecarbon_version", "cpu_model", "tracking_mode", "pue",
}  # fmt: skip

HOOK = textwrap.dedent(
    """
    import os, sys
    NET = {"socket.connect", "socket.getaddrinfo", "socket.gethostbyname", "socket.gethostbyname_ex",
           "socket.gethostbyaddr", "socket.sendto", "socket.sendmsg", "http.client.connect", "urllib.Request"}
    fd = os.open(sys.argv[1], os.O_WRONLY | os.O_CREAT | os.O_APPEND)

    def hook(event, args):
        if event in NET:
            os.write(fd, (event + " " + repr(args)[:200] + "\\n").encode())
            raise OSError("network unreachable (test)")

    sys.addaudithook(hook)
    """
)

JOB = HOOK + textwrap.dedent(
    """
    import time, torch
    from colman.config import EmissionsConfig, ModelConfig, RunConfig, TaskConfig
    from colman.tracking.run import open_run

    runs_dir, name, secs, measure = sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
    configs = {"run": RunConfig(name=name, runs_dir=runs_dir), "model": ModelConfig(encoder="cnn"),
               "task": TaskConfig(scene_type="dynamic"), "emissions": EmissionsConfig(measure_secs=measure)}
    torch.manual_seed(0)
    a = torch.randn(256, 256)
    try:
        with open_run("train", configs, tensorboard=False) as run:
            print("ready", flush=True)
            try:
                end, step = time.time() + secs, 0
                while time.time() < end:
                    a = torch.tanh(a @ a)
                    step += 1
                run.log(step, {"train/steps": step})
            finally:
                if secs > 30:  # an interrupted long job: a slow clean-up (a checkpoint) the scheduler may cut short
                    print("cleanup", flush=True)
                    time.sleep(60)
    except KeyboardInterrupt:
        sys.exit(130)
    """
)


def _start(tmp_path: Path, name: str, secs: float, measure: float) -> subprocess.Popen:
    script = tmp_path / "job.py"
    script.write_text(JOB)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "net.log"), str(tmp_path / "runs"), name, str(secs), str(measure)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip


def _wait_for(proc: subprocess.Popen, word: str, timeout: float = 90) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        if line.strip() == word:
            return
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"job never printed {word!r}: {proc.stderr.read()}")  # type: ignore[union-attr]


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / EMISSIONS_CSV, newline="") as fh:
        return list(csv.DictReader(fh))


def _no_network_tried(tmp_path: Path) -> None:
    log = tmp_path / "net.log"
    attempts = log.read_text() if log.exists() else ""
    assert attempts == "", f"the job tried to reach the network:\n{attempts}"


def test_the_network_probe_sees_an_attempt(tmp_path):
    # the control for the no-network checks below: the same hook records (and refuses) a connection attempt
    script = tmp_path / "probe.py"
    script.write_text(HOOK + "import socket\ntry:\n    socket.create_connection(('192.0.2.1', 9), timeout=1)\n"
                      "except OSError:\n    pass\n")  # fmt: skip
    subprocess.run([sys.executable, str(script), str(tmp_path / "net.log")], check=True, timeout=60)
    assert "socket.getaddrinfo" in (tmp_path / "net.log").read_text()


def test_a_short_real_job_writes_its_emissions_offline(tmp_path, capsys):
    proc = _start(tmp_path, "cnn-d", secs=1.5, measure=0.5)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    run_dir = tmp_path / "runs" / "cnn-d"
    rows = _rows(run_dir)
    assert len(rows) == 1  # one session, rewritten at each measurement, never appended to
    row = rows[0]
    assert EXPECTED_COLUMNS <= set(row)
    assert float(row["energy_consumed"]) > 0 and float(row["cpu_energy"]) > 0 and float(row["emissions"]) > 0
    assert float(row["duration"]) >= 1.5
    assert row["country_iso_code"] == "DEU" and row["project_name"] == "train"
    meta = json.loads((run_dir / EMISSIONS_META).read_text())
    (session,) = meta["sessions"].values()
    assert session["tracker"] == "codecarbon.OfflineEmissionsTracker" and session["settings"]["measure_secs"] == 0.5
    _no_network_tried(tmp_path)

    # the report over this real run: its totals are the CSV's figures
    assert main(["emissions", "report", str(tmp_path / "runs"), "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    (run,) = report["runs"]
    assert run["experiment"] == "CNN-D" and run["group"] == "dynamic"
    assert run["kwh"] == pytest.approx(float(row["energy_consumed"]))
    assert run["kg_co2eq"] == pytest.approx(float(row["emissions"]))
    assert run["hours"] == pytest.approx(float(row["duration"]) / 3600)
    assert report["total"]["kg_co2eq"] == pytest.approx(run["kg_co2eq"])


def test_a_killed_job_keeps_its_emissions_up_to_the_last_measurement(tmp_path):
    proc = _start(tmp_path, "killed", secs=120, measure=0.5)
    _wait_for(proc, "ready")
    time.sleep(2.0)
    proc.kill()  # SIGKILL: no handler, no finally; only the periodic writes can have saved anything
    proc.communicate(timeout=30)
    (row,) = _rows(tmp_path / "runs" / "killed")
    assert float(row["duration"]) >= 1.0 and float(row["energy_consumed"]) > 0
    _no_network_tried(tmp_path)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_an_interrupted_job_writes_its_row_before_its_cleanup(tmp_path, sig):
    # measure_secs = 600: no periodic write during the job, so a row covering it can only come from the signal
    proc = _start(tmp_path, "interrupted", secs=120, measure=600)
    _wait_for(proc, "ready")
    time.sleep(1.5)
    proc.send_signal(sig)
    _wait_for(proc, "cleanup")  # the job is unwinding; a scheduler would SIGKILL it now if the clean-up is slow
    proc.kill()
    proc.communicate(timeout=30)
    (row,) = _rows(tmp_path / "runs" / "interrupted")
    assert float(row["duration"]) >= 1.5 and float(row["energy_consumed"]) > 0
    _no_network_tried(tmp_path)


def _configs(tmp_path: Path, name: str, **em) -> dict:
    return {"run": RunConfig(name=name, runs_dir=str(tmp_path / "runs")), "model": ModelConfig(),
            "task": TaskConfig(scene_type="static"), "emissions": EmissionsConfig(measure_secs=0.5, **em)}  # fmt: skip


def _work(seconds: float) -> None:
    import torch

    a, end = torch.randn(128, 128), time.time() + seconds
    while time.time() < end:
        a = torch.tanh(a @ a)


def test_a_resumed_run_adds_a_session_and_the_report_sums_them(tmp_path, capsys):
    for resume in (False, True):
        with open_run("train", _configs(tmp_path, "cnn-s"), resume=resume, tensorboard=False):
            _work(0.6)
    rows = _rows(tmp_path / "runs" / "cnn-s")
    assert len(rows) == 2 and rows[0]["run_id"] != rows[1]["run_id"]
    assert main(["emissions", "report", str(tmp_path / "runs" / "cnn-s"), "-f", "json"]) == 0
    (run,) = json.loads(capsys.readouterr().out)["runs"]
    assert run["sessions"] == 2 and run["experiment"] == "CNN-S"
    assert run["kwh"] == pytest.approx(sum(float(r["energy_consumed"]) for r in rows))
    assert run["hours"] == pytest.approx(sum(float(r["duration"]) for r in rows) / 3600)


def test_no_emissions_leaves_no_file_and_the_report_says_why(tmp_path, capsys):
    with open_run("train", _configs(tmp_path, "off", emissions=False), tensorboard=False):
        pass
    with open_run("train", _configs(tmp_path, "on"), tensorboard=False):
        _work(0.3)
    assert not (tmp_path / "runs" / "off" / EMISSIONS_CSV).exists()
    assert main(["emissions", "report", str(tmp_path / "runs"), "-f", "csv"]) == 0
    out, err = capsys.readouterr()
    assert [r["run"] for r in csv.DictReader(out.splitlines())] == ["on"]  # the rest is still reported
    assert "off" in err and "tracking was off" in err
