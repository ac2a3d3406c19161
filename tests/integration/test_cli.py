"""The colman command: help for every command, version, and the one-line error path."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from colman.cli.app import main

COMMANDS = ["collect", "finetune-clip", "train", "eval", "emissions", "hpc-pack"]


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "colman.cli.app", *args], capture_output=True, text=True, env=full_env, timeout=120
    )


def test_root_help_lists_all_six_commands(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in COMMANDS:
        assert cmd in out


@pytest.mark.parametrize("cmd", COMMANDS)
def test_command_help(cmd, capsys):
    assert main([cmd, "--help"]) == 0
    assert "Usage: colman" in capsys.readouterr().out


def test_emissions_report_help(capsys):
    assert main(["emissions", "report", "--help"]) == 0
    assert "report" in capsys.readouterr().out


def test_config_field_help_is_the_option_help(capsys):
    import typer.main  # noqa: F401  (rich help renders wide enough with COLUMNS)

    os.environ["COLUMNS"] = "250"
    try:
        assert main(["train", "--help"]) == 0
    finally:
        del os.environ["COLUMNS"]
    out = capsys.readouterr().out
    from colman.config import SimConfig

    help_text = SimConfig.__dataclass_fields__["visibility_distance"].metadata["help"]
    assert help_text.split("(")[0].strip() in " ".join(out.split())


def test_version():
    import colman

    r = run_cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"colman {colman.__version__}"


def test_bad_value_is_one_line_exit_2_no_traceback():
    r = run_cli("train", "--encoder", "resnet")
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "--encoder" in lines[0] and "cnn, clip" in lines[0]
    assert "Traceback" not in r.stderr + r.stdout


def test_debug_shows_the_traceback():
    r = run_cli("--debug", "train", "--encoder", "resnet")
    assert r.returncode != 0 and "Traceback" in r.stderr and "ConfigError" in r.stderr


def test_bad_config_file_is_one_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[train]\nepisodes = -5\n")
    r = run_cli("train", "--config", str(p))
    assert r.returncode == 2 and "train.episodes = -5 is below its minimum 1" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("args", [["eval", "--no-such-option"], ["nosuch"], ["train", "--size"]])
def test_usage_errors_are_one_line_exit_2(args):
    r = run_cli(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--help" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_bare_group_shows_help():
    r = run_cli("emissions")
    assert r.returncode == 0 and "report" in r.stdout


def test_sigterm_during_a_job_exits_130_with_one_line(tmp_path):
    """typer turns KeyboardInterrupt into a return code outside standalone mode; main() must still say so."""
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "colman.cli.app", "eval", "--agent", "random", "--split", "val", "--scenes",
         "FloorPlan221", "--episodes", "200", "--runs-dir", str(tmp_path / "runs"), "--name", "long",
         "--no-emissions"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "COLMAN_CACHE_DIR": str(tmp_path / "cache")},
    )  # fmt: skip
    deadline = time.time() + 120
    while not (tmp_path / "runs" / "long" / "config.json").exists():
        assert proc.poll() is None and time.time() < deadline, "the job ended before it started its run"
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("interrupted:") and "Traceback" not in err
