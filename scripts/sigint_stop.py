"""How long Ctrl-C (SIGINT to the process group) or SIGTERM takes to stop a 2-worker ``colman train`` run.

Measured at three moments: start-up (the workers are still starting), mid-rollout (training), and
mid-checkpoint (a checkpoint's temporary file exists). Prints one line per try:
``MOMENT SIGNAL: stopped in S s (exit C), checkpoint written: yes/no, tracebacks: N``.

    PYTHONPATH=src .venv/bin/python scripts/sigint_stop.py [--tries 3] [--problem furnlift|toy]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FURNLIFT = ["--scenes", "FloorPlan201", "--scene-type", "static", "--max-agent-steps", "24"]


def _cmd(runs: Path, problem: str) -> list[str]:
    base = [sys.executable, "-m", "colman.cli.app", "train", "--runs-dir", str(runs), "--name", "r", "--workers", "2",
            "--val-every", "0", "--no-emissions", "--no-progress", "--episodes", "100000", "--checkpoint-every", "1",
            "--log-every", "1"]  # fmt: skip
    if problem == "toy":
        cfg = runs.parent / "toy.toml"
        cfg.write_text('[train]\nproblem = "toy"\n')
        return [*base, "--config", str(cfg)]
    return [*base, *FURNLIFT]


def _wait(pred, timeout: float, poll: float = 0.001) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(poll)
    return False


def one(moment: str, sig: int, problem: str) -> str:
    with tempfile.TemporaryDirectory() as d:
        runs = Path(d) / "runs"
        err = open(Path(d) / "err.txt", "w+")  # noqa: SIM115
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        p = subprocess.Popen(
            _cmd(runs, problem), stdout=subprocess.DEVNULL, stderr=err, env=env, start_new_session=True
        )
        ck = runs / "r" / "checkpoints"
        metrics = runs / "r" / "metrics.jsonl"
        if moment == "start-up":
            _wait(lambda: metrics.is_file(), 120)  # the run is open: the main process starts its workers now
            time.sleep(0.5)
        elif moment == "mid-rollout":
            _wait(lambda: len(list(ck.glob("ep*.pt"))) >= 2 if ck.is_dir() else False, 300)
            time.sleep(0.3)
        else:
            _wait(lambda: ck.is_dir() and any(ck.glob("ep*.pt")), 300)
            _wait(lambda: any(ck.glob(".*.tmp")), 300, poll=0.0002)
        had = {q.name for q in ck.glob("ep*.pt")} if ck.is_dir() else set()
        t0 = time.monotonic()
        if sig == signal.SIGINT:
            os.killpg(p.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole foreground group
        else:
            p.send_signal(sig)  # as kill / SLURM: the main process
        try:
            code = p.wait(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            code = p.wait()
        dt = time.monotonic() - t0
        now = {q.name for q in ck.glob("ep*.pt")} if ck.is_dir() else set()
        time.sleep(0.5)
        left = subprocess.run(["pgrep", "-a", "-s", str(p.pid)], capture_output=True, text=True).stdout.splitlines()
        left = [x for x in left if "<defunct>" not in x]  # a zombie waiting for init to reap it is gone
        if left and os.environ.get("SHOW_LEFT"):
            print(left)
        err.seek(0)
        text = err.read()
        tb = text.count("Traceback")
        if os.environ.get("SHOW_ERR"):  # the job's stderr, to see where the time goes
            print(text[-3000:])
        name = signal.Signals(sig).name
        return (
            f"{moment} {name}: stopped in {dt:.2f} s (exit {code}), checkpoint written: "
            f"{'yes' if now - had else 'no'}, tracebacks: {tb}, processes left: {len(left)}"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tries", type=int, default=3)
    ap.add_argument("--problem", default="furnlift", choices=["furnlift", "toy"])
    ap.add_argument("--moments", default="start-up,mid-rollout,mid-checkpoint")
    ap.add_argument("--signals", default="SIGINT,SIGTERM")
    a = ap.parse_args()
    for moment in a.moments.split(","):
        for name in a.signals.split(","):
            for _ in range(a.tries):
                print(one(moment, getattr(signal, name), a.problem), flush=True)


if __name__ == "__main__":
    main()
