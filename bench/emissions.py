"""Overhead of emissions tracking: the same short real job (a fixed number of torch matmuls) with and without it.

Figures (min over repeats, alternating the variants so that machine noise hits all of them alike):

- ``job_s``: the job's own loop inside ``open_run``, untracked (baseline), tracked at the default interval (15 s),
  and tracked at 1 s (a measurement and an atomic CSV write every second, a stress case); ``job_cpu_s``: the CPU
  time of the job's thread (less sensitive than wall time to other processes on a shared machine);
- ``tracker_threads_cpu_ms_per_s``: CPU time used by the process's other threads (CodeCarbon's two schedulers and
  our CSV writes) per second of job: what tracking costs whatever else the machine runs;
- ``start_s`` / ``stop_s``: the fixed cost of starting and stopping the tracker, in a fresh process (where
  CodeCarbon probes the hardware once) and again in the same process (the probe is cached).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402

ITERS = 20000
REPEATS = 5


def job() -> tuple[float, float, float]:
    """(wall s, CPU s of this thread, CPU s of the process's other threads: the tracker's) of a fixed job."""
    import torch

    torch.manual_seed(0)
    a = torch.randn(192, 192)
    t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
    for _ in range(ITERS):
        a = torch.tanh(a @ a)
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    return wall, cpu, max(0.0, time.process_time() - p0 - cpu)


def run_once(root: Path, name: str, measure: float | None) -> tuple[float, float, float]:
    from colman.config import EmissionsConfig, RunConfig
    from colman.tracking.run import open_run

    em = EmissionsConfig(emissions=measure is not None, measure_secs=measure or 15.0)
    with open_run("bench", {"run": RunConfig(name=name, runs_dir=str(root)), "emissions": em}, tensorboard=False):
        return job()


FRESH = textwrap.dedent(
    """
    import sys, time
    from colman.config import EmissionsConfig
    from colman.tracking.emissions import track_emissions
    out = []
    for i in range(2):
        t0 = time.perf_counter()
        cm = track_emissions(sys.argv[1] + f"/{i}", EmissionsConfig())
        import os; os.makedirs(sys.argv[1] + f"/{i}", exist_ok=True)
        cm.__enter__()
        t1 = time.perf_counter()
        cm.__exit__(None, None, None)
        out += [t1 - t0, time.perf_counter() - t1]
    print(*out)
    """
)


def main() -> None:
    import torch

    torch.set_num_threads(1)
    bench = Bench("emissions")
    bench.report("loadavg_1min", os.getloadavg()[0], "runnable processes (the machine is shared: wall times are noisy)")
    variants = {"untracked": None, "tracked_15s": 15.0, "tracked_1s": 1.0}
    wall = {k: float("inf") for k in variants}
    cpu = dict(wall)
    others = {k: float("inf") for k in variants}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        run_once(root, "warmup", 15.0)  # imports, CodeCarbon's one-off hardware probe
        for rep in range(REPEATS):
            for key, measure in variants.items():
                w, c, o = run_once(root, f"{key}-{rep}", measure)
                wall[key], cpu[key] = min(wall[key], w), min(cpu[key], c)
                others[key] = min(others[key], o / w)
        fresh = subprocess.run([sys.executable, "-c", FRESH, tmp], capture_output=True, text=True, check=True)
    first_start, first_stop, warm_start, warm_stop = map(float, fresh.stdout.split())
    for key in ("tracked_15s", "tracked_1s"):
        bench.compare(f"job_s.{key}", wall[key], wall["untracked"], "s", iters=ITERS, repeats=REPEATS)
        bench.compare(f"job_cpu_s.{key}", cpu[key], cpu["untracked"], "s")
        bench.report(f"tracker_threads_cpu_ms_per_s.{key}", 1000 * others[key], "ms CPU per s of job")
    bench.report("tracker_threads_cpu_ms_per_s.untracked", 1000 * others["untracked"], "ms CPU per s of job")
    bench.report("start_s.fresh_process", first_start, "s")
    bench.report("stop_s.fresh_process", first_stop, "s")
    bench.report("start_s.same_process", warm_start, "s")
    bench.report("stop_s.same_process", warm_stop, "s")
    print(f"saved {bench.save()}")


if __name__ == "__main__":
    main()
