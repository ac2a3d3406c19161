"""colman train under faults: a worker killed mid-episode, an episode that always kills its worker, Ctrl-C during
start-up, a second writer on a run, a worker count the machine cannot run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from colman.rl.checkpoint import load_checkpoint
from colman.tracking.logger import read_metrics

#: ``colman train`` with faults patched into its hogwild workers (tests/faulty_train.py: colman has no test hooks)
FAULTY_TRAIN = Path(__file__).resolve().parents[1] / "faulty_train.py"


def _toy_cmd(runs: Path, *extra: str, workers: int = 3, faults: tuple[str, ...] = ()) -> list[str]:
    cfg = runs.parent / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\nlr = 0.001\n')
    cli = [sys.executable, str(FAULTY_TRAIN), *faults, "--"] if faults else [sys.executable, "-m", "colman.cli.app"]
    return [*cli, "train", "--config", str(cfg), "--runs-dir", str(runs), "--workers", str(workers),
            "--val-every", "0", "--no-emissions", "--no-progress", *extra]  # fmt: skip


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", **extra}


def _trained(run: Path) -> list[int]:
    return sorted(e for row in read_metrics(run) for e in row.get("episodes", []))


def test_a_worker_killed_mid_episode_loses_and_repeats_no_episode(tmp_path):
    runs = tmp_path / "runs"
    faults = ("--crash-episode", "5", "--crash-once", str(tmp_path / "crashed"))
    cmd = _toy_cmd(runs, "--name", "k", "--episodes", "24", "--log-every", "1", "--checkpoint-every", "100",
                   faults=faults)  # fmt: skip
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert _trained(runs / "k") == list(range(24))  # every index exactly once: 5 again, none running elsewhere
    events = [row["event"] for row in read_metrics(runs / "k") if "perf/workers_replaced" in row]
    assert len(events) == 1 and events[0].endswith(" died (exit code 3) in episode 5 (it runs again); replaced it")
    ck = load_checkpoint(runs / "k")["counters"]
    assert ck["episodes"] == 24 and ck["pending_episodes"] == [] and ck["next_episode"] == 24


def test_an_episode_that_always_kills_its_worker_stops_the_run(tmp_path):
    runs = tmp_path / "runs"
    cmd = _toy_cmd(runs, "--name", "k", "--episodes", "40", "--log-every", "1", "--checkpoint-every", "100",
                   faults=("--crash-episode", "5"))  # fmt: skip
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and err[-1].startswith("error: episode 5 made its worker die 3 times (last exit code 3)")
    assert "Traceback" not in r.stderr
    assert sum("died (exit code 3) in episode 5" in line for line in err) == 2  # replaced twice, then it stops
    ck = load_checkpoint(runs / "k")["counters"]  # the progress so far is kept, episode 5 still to run
    assert 5 in ck["pending_episodes"] and 5 not in _trained(runs / "k")
    assert ck["episodes"] == len(_trained(runs / "k")) < 40


def _workers(pid: int) -> list[int]:
    """The worker processes of trainer ``pid`` (its children started by multiprocessing's spawn)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            kids = [int(x) for x in fh.read().split()]
    except FileNotFoundError:
        return []
    out = []
    for k in kids:
        try:
            if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes():
                out.append(k)
        except OSError:
            pass
    return out


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0] == "Z"  # a zombie is dead
    except FileNotFoundError:
        return True


def test_sigint_during_startup_of_a_multiworker_run_stops_it_at_once(tmp_path):
    runs = tmp_path / "runs"
    # the workers take 60 s to start: the Ctrl-C surely lands while they start
    cmd = _toy_cmd(runs, "--name", "k", "--episodes", "1000", workers=2, faults=("--slow-start", "60"))
    proc = subprocess.Popen(cmd, env=_env(), stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 120
        while len(_workers(proc.pid)) < 2 and time.time() < deadline:
            time.sleep(0.1)
        workers = _workers(proc.pid)
        assert len(workers) == 2
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C does: to the whole process group
        _, err = proc.communicate(timeout=30)  # (a hang limit; it takes a few seconds)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("interrupted:")
    assert not (runs / "k" / "checkpoints").exists()  # nothing was learned: nothing to save
    assert all(_gone(w) for w in workers)


def test_a_second_trainer_on_a_run_is_refused_and_the_first_one_finishes(tmp_path):
    runs = tmp_path / "runs"
    first = subprocess.Popen(_toy_cmd(runs, "--name", "k", "--episodes", "100000", "--checkpoint-every", "20",
                                      workers=1), env=_env(), stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        last = runs / "k" / "checkpoints" / "last.pt"
        deadline = time.time() + 240
        while not last.is_file() and time.time() < deadline:
            time.sleep(0.2)
        second = _toy_cmd(runs, "--resume", "k", "--episodes", "200000", workers=1)
        r = subprocess.run(second, env=_env(), capture_output=True, text=True, timeout=300)
        err = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(err) == 1, r.stderr
        assert f"is being written by another colman process (pid {first.pid} on " in err[0]
        first.send_signal(signal.SIGKILL)
        first.wait(30)
        at_kill = load_checkpoint(last)["counters"]["episodes"]
        resume = _toy_cmd(runs, "--resume", "k", "--episodes", str(at_kill + 5), workers=1)
        r = subprocess.run(resume, env=_env(), capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr  # the killed trainer's lock does not block the resume
        assert load_checkpoint(last)["counters"]["episodes"] == at_kill + 5
    finally:
        if first.poll() is None:
            first.kill()


def test_workers_far_above_the_cpus_are_refused_before_anything_starts(tmp_path):
    runs = tmp_path / "runs"
    n = 4 * len(os.sched_getaffinity(0)) + 1
    r = subprocess.run(_toy_cmd(runs, "--name", "k", workers=n), env=_env(), capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and err[0].startswith(f"error: --workers {n} is too many"), r.stderr
    assert not runs.exists()
