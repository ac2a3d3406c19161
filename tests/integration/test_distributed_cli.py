"""``colman train --distributed`` end to end under torchrun (2 gloo ranks on localhost, the toy problem): rank 0
alone writes the run, the group resumes from rank 0's checkpoint, a signal stops every rank at the same update,
and bad launches fail with one line."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from colman.cli.app import main
from colman.rl.checkpoint import load_checkpoint
from colman.tracking.logger import read_metrics

TORCHRUN = str(Path(sys.executable).with_name("torchrun"))


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _torchrun(runs: Path, *args: str) -> list[str]:
    cfg = runs.parent / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\nlr = 0.001\n')
    return [TORCHRUN, "--nproc-per-node", "2", "--master-addr", "127.0.0.1", "--master-port", str(_port()),
            "-m", "colman.cli.app", "train", "--distributed", "--config", str(cfg), "--runs-dir", str(runs),
            "--no-emissions", "--no-progress", *args]  # fmt: skip


def _flat(text: str) -> str:
    """Without whitespace: rich wraps long lines (and paths) at the terminal width."""
    return "".join(text.split())


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "COLMAN_DIST_BACKEND": "gloo", "PYTHONUNBUFFERED": "1"}


def test_two_ranks_train_log_once_and_resume_as_a_group(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    runs = tmp_path / "runs"
    # validation in its own process on rank 0 here; inline (--serial) after the resume
    args = [
        "--episodes",
        "12",
        "--log-every",
        "2",
        "--val-every",
        "6",
        "--val-episodes",
        "2",
        "--checkpoint-every",
        "6",
    ]
    r = subprocess.run(_torchrun(runs, "--name", "d", *args), env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    err = _flat(r.stderr)
    assert err.count("trainingrun") == 1 and _flat("on 2 rank(s) (torchrun, gloo") in err, (
        r.stderr
    )  # rank 0 speaks, alone
    assert sorted(p.name for p in runs.iterdir()) == ["d"]
    rows = list(read_metrics(runs / "d"))
    assert [x["step"] for x in rows if "train/success" in x] == [2, 4, 6, 8, 10, 12], rows  # one row per step
    assert [x["step"] for x in rows if "val/success" in x] == [6, 12], rows
    assert all(x["perf/ranks"] == 2.0 for x in rows if "train/success" in x)
    ck = load_checkpoint(runs / "d")
    assert ck["counters"]["episodes"] == 12 and ck["distributed"]["rank_episodes"] == [6, 6]
    assert sorted(p.name for p in (runs / "d" / "checkpoints").iterdir()) == ["ep0000006.pt", "ep0000012.pt",
                                                                               "last.pt"]  # fmt: skip
    # resuming without --distributed would train on as a hogwild run: refused, the run untouched
    before = (runs / "d" / "checkpoints" / "last.pt").read_bytes()
    code, err = _one_line(["train", "--resume", "d", "--runs-dir", str(runs), "--episodes", "16", "--no-emissions",
                           "--no-progress"], capsys)  # fmt: skip
    assert code == 2 and len(err) == 1 and "--distributed --resume d" in err[0], err
    assert (runs / "d" / "checkpoints" / "last.pt").read_bytes() == before
    # with --distributed, the same refusals as a hogwild resume: nothing left to train (12 <= 12 done)
    code, err = _one_line(["train", "--distributed", "--resume", "d", "--runs-dir", str(runs), "--episodes", "12",
                           "--no-emissions", "--no-progress"], capsys)  # fmt: skip
    assert code == 2 and len(err) == 1 and "trained 12 episodes already" in err[0], err
    assert (runs / "d" / "checkpoints" / "last.pt").read_bytes() == before
    r = subprocess.run(_torchrun(runs, "--resume", "d", "--episodes", "16", "--serial", "--val-every", "2"),
                       env=_env(), capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert _flat(f"resuming {runs / 'd'} at episode 12 on 2 rank(s)") in _flat(r.stderr), r.stderr
    ck2 = load_checkpoint(runs / "d")
    assert ck2["counters"]["episodes"] == 16 and ck2["distributed"]["rank_episodes"] == [8, 8]
    assert ck2["counters"]["updates"] > ck["counters"]["updates"]
    rows = list(read_metrics(runs / "d"))
    assert [x["step"] for x in rows if "train/success" in x][-2:] == [14, 16]
    assert [x["step"] for x in rows if "val/success" in x] == [6, 12, 14, 16], rows


def _one_line(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    code = main(args)
    return code, capsys.readouterr().err.strip().splitlines()


def test_bad_launches_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, monkeypatch):
    runs = tmp_path / "runs"
    base = ["train", "--distributed", "--runs-dir", str(runs), "--no-emissions", "--no-progress"]
    code, err = _one_line([*base, "--resume", "nope"], capsys)  # a group of one (no launcher): rank 0 refuses
    assert code == 2 and len(err) == 1 and err[0].startswith("error:") and "nope" in err[0] and not runs.exists()
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("MASTER_ADDR", "127.0.0.1")
    monkeypatch.setenv("MASTER_PORT", str(_port()))
    code, err = _one_line([*base, "--name", "x"], capsys)
    assert code == 2 and len(err) == 1 and "rank 3 of a group of 2" in err[0] and not runs.exists()


def test_sigterm_stops_every_rank_at_one_update_and_rank_0_checkpoints(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    proc = subprocess.Popen(_torchrun(runs, "--name", "s", "--episodes", "100000", "--checkpoint-every", "40",
                                      "--val-every", "0"), env=_env(), stderr=subprocess.PIPE, text=True)  # fmt: skip
    first = runs / "s" / "checkpoints" / "ep0000040.pt"
    deadline = time.time() + 240
    while not first.exists():
        assert time.time() < deadline and proc.poll() is None, "no first checkpoint"
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)  # torchrun passes it on to both ranks
    _, err = proc.communicate(timeout=120)
    assert proc.returncode != 0
    ck = load_checkpoint(runs / "s")
    assert ck["counters"]["episodes"] > 40 and sum(ck["distributed"]["rank_episodes"]) == ck["counters"]["episodes"]
    assert any(r.get("perf/checkpoint") and r["step"] == ck["counters"]["episodes"] for r in read_metrics(runs / "s"))
    assert _flat(f"stopped by a signal at episode {ck['counters']['episodes']}") in _flat(err), err


def test_furnlift_group_of_one_trains_and_eval_reads_its_checkpoint(tmp_path: Path) -> None:
    """No launcher: a group of one, in this process, on FurnLift (the scene-shard path), then colman eval."""
    runs = str(tmp_path / "runs")
    tiny = ["--scenes", "FloorPlan201,FloorPlan202", "--max-agent-steps", "24", "--no-emissions", "--no-progress"]
    assert main(["train", "--distributed", "--name", "f", "--episodes", "2", "--val-every", "0", "--runs-dir", runs,
                 *tiny]) == 0  # fmt: skip
    ck = load_checkpoint(tmp_path / "runs" / "f")
    assert ck["counters"]["episodes"] == 2 and ck["distributed"]["world_size"] == 1
    code = main(["eval", "--checkpoint", str(tmp_path / "runs" / "f" / "checkpoints" / "last.pt"), "--split", "val",
                 "--scenes", "FloorPlan221", "--episodes", "1", "--runs-dir", runs, "--name", "ev", "--no-emissions"])  # fmt: skip
    assert code == 0


def _group_of_one(runs: Path, *args: str) -> list[str]:
    cfg = runs.parent / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\nlr = 0.001\n')
    return [sys.executable, "-m", "colman.cli.app", "train", "--distributed", "--config", str(cfg), "--runs-dir",
            str(runs), "--envs", "3", "--rollout", "6", "--device", "cpu", "--val-every", "0", "--log-every", "1",
            "--no-emissions", "--no-progress", *args]  # fmt: skip


@pytest.mark.parametrize("how", ["sigterm", "kill-9"])
def test_a_stopped_group_resumes_and_trains_every_episode_once(tmp_path: Path, how: str) -> None:
    """Stopped mid-run (SIGTERM: a checkpoint of the stop; kill -9: the last periodic one), then resumed: every
    episode index of the run is logged exactly once, in-flight episodes included (each rank's ledger)."""
    runs = tmp_path / "runs"
    env = {**_env(), "COLMAN_DIST_BACKEND": "gloo"}
    proc = subprocess.Popen(_group_of_one(runs, "--name", "g", "--episodes", "100000", "--checkpoint-every", "10"),
                            env=env, stderr=subprocess.PIPE, text=True)  # fmt: skip
    ckpts = runs / "g" / "checkpoints"
    deadline = time.time() + 240
    while len(list(ckpts.glob("ep*.pt")) if ckpts.is_dir() else []) < 2:
        assert time.time() < deadline and proc.poll() is None, "no second checkpoint"
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM if how == "sigterm" else signal.SIGKILL)
    proc.communicate(timeout=120)
    assert proc.returncode != 0
    ck = load_checkpoint(runs / "g")
    done = ck["counters"]["episodes"]
    # (>= 10: a kill -9 between the second ep*.pt and its last.pt leaves last.pt at the first)
    assert done >= 10 and ck["distributed"]["rank_ledgers"][0]["pending_episodes"], ck["distributed"]  # in flight
    total = done + 12
    r = subprocess.run(_group_of_one(runs, "--resume", "g", "--episodes", str(total)), env=env, capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert load_checkpoint(runs / "g")["counters"]["episodes"] == total
    logged = [e for row in read_metrics(runs / "g") if "train/success" in row for e in row["episodes"]]
    assert sorted(logged) == list(range(total))  # none lost, none doubled


@pytest.mark.cuda
@pytest.mark.skipif(
    not torch.cuda.is_available(), reason="no CUDA device here: the distributed CUDA path (NCCL, the model on the "
    "rank's GPU) is tested where torch sees one",
)  # fmt: skip
def test_a_group_of_one_trains_on_its_gpu(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    cfg = tmp_path / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\nlr = 0.001\n')
    assert main(["train", "--distributed", "--config", str(cfg), "--runs-dir", str(runs), "--name", "c", "--envs", "4",
                 "--rollout", "6", "--device", "cuda", "--episodes", "12", "--val-every", "6", "--val-episodes", "2",
                 "--no-emissions", "--no-progress"]) == 0  # fmt: skip
    ck = load_checkpoint(runs / "c")
    assert ck["counters"]["episodes"] == 12 and ck["counters"]["updates"] > 0
    assert [r["step"] for r in read_metrics(runs / "c") if "val/success" in r] == [6, 12]
