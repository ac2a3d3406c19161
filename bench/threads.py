"""The bare command against the tuned one: ``colman eval --checkpoint`` typed in a shell with no thread variables,
and the same command with ``OMP_NUM_THREADS=1`` (and MKL/OpenBLAS) set, as the Makefile and the demo export.

colman chooses its own thread counts (colman.threads), so the two should take the same time: the ratio
(bare / tuned) is the figure, ~1 is the goal. Left to torch's own thread count on a 2-core machine whose cores are
busy, a command can take up to ten times as long (torch's two OpenMP threads spin-waiting for each other). The busy cores are part of
the measurement: ``COLMAN_BENCH_LOAD`` spinning processes (default 1) compete for the CPUs during both runs, as
other jobs do on a shared machine. Each command runs ``COLMAN_BENCH_REPEAT`` times (default 2), alternating; the
figure is the best of each.

    python bench/threads.py
"""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402
from colman.threads import NATIVE_THREAD_VARS  # noqa: E402


def _spin() -> None:
    while True:
        pass


def _colman(*args: str, env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "colman.cli.app", *args], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    b = Bench("threads")
    bare = {k: v for k, v in os.environ.items() if k not in NATIVE_THREAD_VARS}
    tuned = {**bare, **dict.fromkeys(NATIVE_THREAD_VARS, "1")}
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) / "runs"
        common = ["--runs-dir", str(runs), "--no-emissions"]
        _colman("train", "--encoder", "cnn", "--head", "sync", "--scenes", "FloorPlan201", "--episodes", "1",
                "--workers", "1", "--val-every", "0", "--name", "t", "--no-progress", *common, env=tuned)  # fmt: skip
        ev = [
            "eval",
            "--checkpoint",
            str(runs / "t" / "checkpoints" / "last.pt"),
            "--scenes",
            "FloorPlan221",
            "--episodes",
            "1",
            "--max-agent-steps",
            "100",
        ]
        spinners = [mp.Process(target=_spin, daemon=True) for _ in range(int(os.environ.get("COLMAN_BENCH_LOAD", "1")))]
        for p in spinners:
            p.start()
        try:
            times: dict[str, list[float]] = {"bare": [], "tuned": []}
            for k in range(int(os.environ.get("COLMAN_BENCH_REPEAT", "2"))):
                times["bare"].append(_colman(*ev, "--name", f"bare{k}", *common, env=bare))
                times["tuned"].append(_colman(*ev, "--name", f"tuned{k}", *common, env=tuned))
        finally:
            for p in spinners:
                p.terminate()
    b.compare("eval_checkpoint_s", min(times["bare"]), min(times["tuned"]), "s", load=len(spinners))
    b.save()


if __name__ == "__main__":
    main()
