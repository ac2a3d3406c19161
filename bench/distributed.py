"""``colman train --distributed`` on this machine: agent-steps/s of 1 vs 2 ranks, and the all-reduce behind a scaling
estimate for N nodes.

Figures (all measured in this run):

- ``furnlift_2ranks_agent_steps_per_s`` vs the 1-rank baseline: FurnLift on the embedded simulator, the default
  CNN SYNC model, the first episodes of the DAgger warm start, ranks started by torchrun (gloo), each running the
  batched learner on ``ENVS`` environments. Steady state: agent
  steps between the first and the last metric row over the time between them (start-up and imports excluded).
  ``furnlift_hogwild_2workers_agent_steps_per_s``, the single-node default on the same episodes, for reference;
- ``rollout_ms_per_update``: rank 0's rollout time per update in the 1-rank run (an update's cost without
  communication); ``sync_ms_per_update_2ranks``: the all-reduce in the 2-rank run, waiting for the slower rank
  included;
- ``allreduce_ms``: one all-reduce of the real gradient buffer (the SYNC CNN's trainable parameters plus the control
  slots, float32) between 2 gloo ranks on localhost, median of 20; ``allreduce_small_ms``: the same for 64 floats
  (the latency term);
- ``estimate_*``: the ring all-reduce model t(N) = 2 (N-1)/N * S/B + 2 (N-1) * a, with a and B fitted to the two
  measured all-reduces, and the efficiency t_rollout / (t_rollout + t(N)) of N ranks (stragglers not included).

The machine has 2 cores that other jobs share: 2 ranks cannot beat 2x here, and the figures move with the load.
"""

from __future__ import annotations

import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402

EPISODES = 12
REPEATS = 20
BIN = Path(sys.executable).parent


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rows(run: Path) -> list[dict]:
    return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x.strip()]


def steady_rate(run: Path) -> float:
    """Agent-steps per second between the first and the last train/* row (excludes start-up)."""
    rows = [r for r in _rows(run) if "perf/agent_steps_total" in r]
    first, last = rows[0], rows[-1]
    return (last["perf/agent_steps_total"] - first["perf/agent_steps_total"]) / max(last["time"] - first["time"], 1e-9)


def mean_of(run: Path, key: str) -> float:
    values = [r[key] for r in _rows(run) if key in r][1:]  # the first window holds the start-up
    return statistics.fmean(values) if values else float("nan")


#: Environments per rank (the batched learner's batch on each rank).
ENVS = 2


def train(runs: Path, name: str, ranks: int | None, workers: int = 1) -> Path:
    common = ["--runs-dir", str(runs), "--name", name, "--episodes", str(EPISODES), "--scenes", "living-train",
              "--val-every", "0", "--log-every", "2", "--checkpoint-every", "1000", "--no-emissions", "--no-progress"]  # fmt: skip
    if ranks is None:  # the hogwild pool
        cmd = [str(BIN / "colman"), "train", "--workers", str(workers), *common]
    else:
        cmd = [str(BIN / "torchrun"), "--nproc-per-node", str(ranks), "--master-addr", "127.0.0.1",
               "--master-port", str(_port()), "-m", "colman.cli.app", "train", "--distributed", "--envs", str(ENVS), "--device", "cpu", *common]  # fmt: skip
    env = {**os.environ, "COLMAN_DIST_BACKEND": "gloo"}
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=900)
    return runs / name


def _allreduce_rank(rank: int, port: int, sizes: list[int], out: str) -> None:
    import torch
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    result = {}
    for n in sizes:
        buf = torch.randn(n)
        for _ in range(3):
            dist.all_reduce(buf)
        times = []
        for _ in range(REPEATS):
            dist.barrier()
            t0 = time.perf_counter()
            dist.all_reduce(buf)
            times.append(time.perf_counter() - t0)
        result[n] = statistics.median(times)
    if rank == 0:
        Path(out).write_text(json.dumps(result))
    dist.destroy_process_group()


def allreduce_seconds(sizes: list[int]) -> dict[int, float]:
    import torch.multiprocessing as mp

    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "ar.json")
        mp.start_processes(_allreduce_rank, args=(_port(), sizes, out), nprocs=2, start_method="spawn")
        return {int(k): v for k, v in json.loads(Path(out).read_text()).items()}


def gradient_floats() -> int:
    """Length of the update's all-reduce buffer for the default FurnLift model (what one update all-reduces)."""
    from colman.config import ModelConfig, SimConfig, TaskConfig
    from colman.rl.problems.furnlift_adapter import build_furnlift_model
    from colman.rl.strategies.hogwild.shared_optim import trainable_parameters

    params = trainable_parameters(build_furnlift_model(ModelConfig(), SimConfig(), TaskConfig()))
    return sum(p.numel() for p in params) + len(params) + 3  # gradients, has-gradient flags, 3 control numbers


def main() -> None:
    bench = Bench("distributed")
    n = gradient_floats()
    bench.report("gradient_buffer_mb", n * 4 / 1e6, "MB")
    ar = allreduce_seconds([64, n])
    t_small, t_big = ar[64], ar[n]
    bench.report("allreduce_ms", 1000 * t_big, "ms")
    bench.report("allreduce_small_ms", 1000 * t_small, "ms")
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        one = train(runs, "r1", 1)
        two = train(runs, "r2", 2)
        hog = train(runs, "h2", None, workers=2)
        sps1, sps2, sps_h = steady_rate(one), steady_rate(two), steady_rate(hog)
        bench.compare("furnlift_2ranks_agent_steps_per_s", sps2, sps1, "agent-steps/s", baseline_is="1 rank")
        bench.compare("furnlift_hogwild_2workers_agent_steps_per_s", sps_h, sps1, "agent-steps/s",
                      baseline_is="1 rank of --distributed")  # fmt: skip
        t_roll = mean_of(one, "perf/rollout_ms") / 1000
        bench.report("rollout_ms_per_update", 1000 * t_roll, "ms")
        bench.report("sync_ms_per_update_2ranks", mean_of(two, "perf/sync_ms"), "ms")
    # ring model at N = 2: t_small = 2a (+ tiny payload), t_big = S/B + 2a
    alpha = t_small / 2
    inv_bw = max(t_big - t_small, 1e-9) / (n * 4)  # seconds per byte
    bench.report("estimate_loopback_gb_per_s", 1e-9 / inv_bw, "GB/s")
    for nodes in (2, 4, 8, 16, 64):
        t = 2 * (nodes - 1) / nodes * n * 4 * inv_bw + 2 * (nodes - 1) * alpha
        eff = t_roll / (t_roll + t)
        bench.report(f"estimate_allreduce_ms_{nodes}", 1000 * t, "ms")
        bench.report(f"estimate_efficiency_{nodes}", eff, "fraction")
    print(f"saved {bench.save()}")


if __name__ == "__main__":
    main()
