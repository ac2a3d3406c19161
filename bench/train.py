"""Training throughput: trained agent-steps/s of CNN+SYNC with 1 and 2 hogwild workers on FurnLift (embedded
simulator), against the CNN+SYNC model's forward+backward ceiling at the same batch shape, measured in the same run.

- ceiling: one worker's model work only: 50 joint steps of forward at [1, 2, 84, 84, 3] uint8, then backward of
  a loss over the rollout, on one thread; agent-steps/s = 2 * 50 / time. With W workers on W cores the ceiling is
  W times that (each worker has its own core).
- trained: ``colman train`` machinery (shared model, shared Adam, env, losses, pushes), pure RL after the warm
  start (no expert steps: the A3C loss on every rollout), measured between the first and last episode reports so
  process start-up is excluded.
- trainer overhead without the simulator: the same worker loop in-process over a null environment (fixed frames).
- the trained figures again without the imitation loss (the expert never plans): the expert's share of the time.
- the 2-core ceiling two ways: twice the 1-core figure (the goal, >= 0.65 of it, is stated against that),
  and two processes running the ceiling loop at the same time (what two cores of this machine give the model
  while the other users' jobs and the memory system are shared: the attainable ceiling).
Ceilings are means over rollouts, not the best one (on a shared machine an optimistic outlier). The load average is
reported before and after; and the hours 100k training episodes take at the 2-worker rate.

Batched mode (``--trainer batched``, ``COLMAN_BENCH_TRAIN_ENVS`` environments, default 4, on all the process's
threads), on the same episodes as the hogwild pool (the same count, seeded by index):
- its ceiling: the batched model's own forward+backward, 50 joint steps at ``[N, 2, 84, 84, 3]``, the same threads;
- trained: agent-steps/s between the first and the last batch of episode reports (episodes here all run to the
  cap, so the N environments finish theirs together: the first batch's time holds the start-up and is left out);
- ratios: trained batched / 2 hogwild workers (goal >= 2) and / its ceiling (goal >= 0.8); hours for 100k episodes;
  and a second run with a ceiling rollout after each of its rollouts, its rate / those ceilings (``_interleaved``:
  both in the same seconds, see bench/_interleave.py).
- the same with the environments in sampler processes (``--samplers K``, frames in shared memory, the expert
  planning while the learner runs its forward): K = 1 and 2 at 1 learner thread, K = 2 at every core.
- with ``--amp`` (the policy forward under bfloat16 autocast), where the CPU runs bfloat16 in hardware (AMX or
  AVX512-BF16; ``COLMAN_BENCH_TRAIN_AMP=0`` leaves it out, ``1`` times it anyway): its own ceiling at bfloat16, the
  trained rate against the 2 hogwild workers, its ceiling and the float32 batched run of the same run; and with
  ``--samplers 2`` too.
``COLMAN_BENCH_TRAIN_QUICK=1`` measures only the 1-core ceiling, the 2-worker pool and batched mode;
``COLMAN_BENCH_TRAIN_THREADS`` (e.g. ``1``) the learner threads batched mode is timed at;
``COLMAN_BENCH_TRAIN_CEILINGS`` (e.g. ``1,4,16,32``) adds a sweep of the batched model's ceiling over batch sizes;
``COLMAN_BENCH_TRAIN_PRIVATE_VIEWS=1`` times batched mode again with a private view cache per environment (no
pooling), against the pooled cache in the same run;
``COLMAN_BENCH_TRAIN_WARMUP`` (episodes, default 0) leaves the first episode reports of every trained run out of
its rate, hogwild and batched alike (batched: rounded up to a whole batch of N): the first minutes of a run fill
the simulator's view cache and the allocator's pools, which a 100k-episode run pays once. Each trained run then
also reports its rate over the whole run (``..._whole_run``), as the default measures it.
"""

from __future__ import annotations

import os
import sys
import tempfile
from functools import partial
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _ceilings import ROLLOUT, batched_ceiling, batched_ceiling_rollout, ceiling, ceiling_concurrent  # noqa: E402
from _common import Bench  # noqa: E402
from _interleave import interleaved  # noqa: E402
from _null_env import null_env_rate  # noqa: E402
from colman.config import (  # noqa: E402
    A3CConfig,
    DaggerConfig,
    EmissionsConfig,
    ModelConfig,
    RunConfig,
    SimConfig,
    TaskConfig,
)
from colman.config.settings import TrainSettings
from colman.rl.loop import Trainer  # noqa: E402
from colman.tracking.logger import read_metrics  # noqa: E402
from colman.tracking.run import open_run  # noqa: E402

EPISODES = int(os.environ.get("COLMAN_BENCH_TRAIN_EPISODES", "12"))
CAP = 200  # agent-steps per episode (100 joint steps: two rollouts each)
ENVS = int(os.environ.get("COLMAN_BENCH_TRAIN_ENVS", "4"))
QUICK = os.environ.get("COLMAN_BENCH_TRAIN_QUICK", "") == "1"
#: Learner threads batched mode is timed at (comma-separated; default: 1 and every core). On an oversubscribed
#: machine 2 threads run 5-10x slower than 1 (the threads wait for each other): "1" then keeps the run short.
THREADS = [int(x) for x in os.environ.get("COLMAN_BENCH_TRAIN_THREADS", "").split(",") if x.strip()]
#: Batch sizes (environments) of a ceiling sweep, e.g. "1,4,8,16,32": the batched model's forward+backward at each,
#: against its own batch-1 figure at the same threads. It bounds what any batched learner can gain over batch-1
#: workers on this CPU, whatever its overlap of simulator and model (empty: no sweep).
SWEEP = [int(x) for x in os.environ.get("COLMAN_BENCH_TRAIN_CEILINGS", "").split(",") if x.strip()]
PRIVATE = os.environ.get("COLMAN_BENCH_TRAIN_PRIVATE_VIEWS", "") == "1"
WARMUP = int(os.environ.get("COLMAN_BENCH_TRAIN_WARMUP", "0"))
#: Time batched mode with --amp too: "auto" (default) where the CPU has bfloat16 instructions, "1" always, "0" never.
AMP = os.environ.get("COLMAN_BENCH_TRAIN_AMP", "auto")
#: Each trained run's rate over the whole run (the default rule), where WARMUP leaves episodes out: name -> rate.
WHOLE: dict[str, float] = {}


def window_rate(rows: list[dict[str, Any]], skip: int) -> float:
    """agent-steps/s of the episode reports after the first ``skip`` (>= 1), timed from the ``skip``-th report."""
    rows = sorted(rows, key=lambda r: r["time"])
    skip = max(1, min(skip, len(rows) - 1))
    return sum(r["train/ep_length"] for r in rows[skip:]) / max(rows[-1]["time"] - rows[skip - 1]["time"], 1e-9)


def loadavg() -> float:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except OSError:
        return float("nan")


def trained_rate(workers: int, root: Path, *, expert: bool = True) -> tuple[float, float]:
    """(agent-steps/s between the first and last episode reports, mean agent-steps per episode).

    expert=False: no imitation loss, so the expert never plans (isolates the expert's cost).
    """
    name = f"w{workers}" + ("" if expert else "-noexpert")
    cfg = TrainSettings.from_configs(
        {
            "run": RunConfig(name=name, runs_dir=str(root), seed=1),
            "sim": SimConfig(),
            "task": TaskConfig(scenes="FloorPlan201,FloorPlan202", scene_type="static", max_agent_steps=CAP),
            "model": ModelConfig(encoder="cnn", head="sync"),
            "train": A3CConfig(
                episodes=EPISODES, workers=workers, serial=False, log_every=1, val_every=0, checkpoint_every=10_000
            ),  # fmt: skip
            "dagger": DaggerConfig(warm_episodes=0, imitation_coef=1.0 if expert else 0.0),
            "emissions": EmissionsConfig(emissions=False),
        }
    )
    with open_run("train", cfg, tensorboard=False) as run:
        Trainer(cfg, run, progress=False).train()
    rows = [r for r in read_metrics(root / name) if "train/ep_length" in r]
    steps = [r["train/ep_length"] for r in rows]
    if WARMUP:
        WHOLE[name] = window_rate(rows, 1)
    return window_rate(rows, max(1, WARMUP)), sum(steps) / len(steps)


def interleaved_batched(n: int, root: Path, threads: int, amp: bool = False) -> tuple[float, float]:
    """(trained, ceiling) agent-steps/s of a batched run with a ceiling rollout after each of its rollouts
    (bench/_interleave.py); the rollouts after the first batch of episodes (and WARMUP) are counted."""
    rollout = batched_ceiling_rollout(n, amp)
    root.mkdir()
    with interleaved(rollout, 2 * ROLLOUT * n, max(n, -(-WARMUP // n) * n)) as rec:
        trained_rate_batched(n, root, threads=threads, amp=amp)
    return rec.trained(), rec.ceiling()


def trained_rate_batched(n: int, root: Path, samplers: int = 0, threads: int = 0, amp: bool = False) -> float:
    """agent-steps/s of ``--trainer batched`` with ``n`` environments (``--threads``, ``--amp``), after its first
    batch of episodes."""
    name = f"batched{n}-k{samplers}"
    cfg = TrainSettings.from_configs(
        {
            "run": RunConfig(name=name, runs_dir=str(root), seed=1),
            "sim": SimConfig(),
            "task": TaskConfig(scenes="FloorPlan201,FloorPlan202", scene_type="static", max_agent_steps=CAP),
            "model": ModelConfig(encoder="cnn", head="sync"),
            "train": A3CConfig(
                episodes=EPISODES,
                trainer="batched",
                algo="a3c",  # the learner's own pace: one A3C step per 50-step rollout, as the figures before the
                rollout=50,  # recipe became the default (its updates per episode are bench/learn.py's measure)
                envs=n,
                samplers=samplers,
                threads=threads,
                device="cpu",
                amp=amp,
                log_every=1,
                val_every=0,
                checkpoint_every=10_000,
            ),  # fmt: skip
            "dagger": DaggerConfig(warm_episodes=0, imitation_coef=1.0),
            "emissions": EmissionsConfig(emissions=False),
        }
    )
    with open_run("train", cfg, tensorboard=False) as run:
        Trainer(cfg, run, progress=False).train()
    rows = [r for r in read_metrics(root / name) if "train/ep_length" in r]
    # the first batch ends together and holds the start-up; WARMUP episodes more, in whole batches
    if WARMUP:
        WHOLE[f"{root.name}/{name}"] = window_rate(rows, n)
    return window_rate(rows, max(n, -(-WARMUP // n) * n))


def private_views(run: Any) -> Any:
    """``run()`` with every new simulator controller on a cache of its own (no pooling): the pooled cache's baseline."""
    from colman.sim.embedded.controller import controller
    from colman.sim.embedded.rendering.views import ViewCache

    pooled = controller.process_views
    controller.process_views = lambda nbytes, owner: (ViewCache(nbytes), lambda: None)
    try:
        return run()
    finally:
        controller.process_views = pooled


def report_whole(b: Any) -> None:
    """Where WARMUP left episodes out: each trained run's rate over the whole run too."""
    if WARMUP:
        b.report("warmup_episodes_left_out", WARMUP, "episodes (batched: rounded up to a whole batch)")
    for name, rate in WHOLE.items():
        b.report(f"whole_run_{name.replace('/', '_').replace('-', '_')}", rate, "agent-steps/s (from the first report)")


def use_amp() -> bool:
    from colman.rl.strategies.batched.policy import cpu_has_bf16

    return AMP == "1" or (AMP == "auto" and cpu_has_bf16())


def amp_batched(b: Any, root: Path, tag: str, rb: float, r2: float) -> None:
    """Batched mode with --amp: its bfloat16 ceiling, and the trained rate against the 2 hogwild workers, that
    ceiling and the float32 batched rate ``rb`` of the same run."""
    ceil_a = batched_ceiling(ENVS, amp=True)
    b.report(f"ceiling_batched{ENVS}_fwd_bwd_{tag}_amp", ceil_a, "agent-steps/s (bfloat16 forward)")
    root.mkdir()
    ra = trained_rate_batched(ENVS, root, threads=torch.get_num_threads(), amp=True)
    name = f"furnlift_cnn_sync_batched{ENVS}_{tag}_amp"
    b.compare(f"{name}_vs_2workers", ra, r2, "agent-steps/s (goal ratio >= 2)")
    b.compare(f"{name}_vs_ceiling", ra, ceil_a, "agent-steps/s (its bfloat16 ceiling)")
    ri, ci = interleaved_batched(ENVS, root.parent / f"{root.name}-interleaved", torch.get_num_threads(), amp=True)
    b.compare(f"{name}_vs_ceiling_interleaved", ri, ci, "agent-steps/s (its bfloat16 ceiling, interleaved)")
    b.compare(f"{name}_vs_float32", ra, rb, "agent-steps/s")
    for steps in (500, 200):
        b.report(
            f"hours_100k_episodes_at_{steps}_agent_steps_batched{ENVS}_{tag}_amp", 100_000 * steps / ra / 3600, "h"
        )
    # with the model twice as fast, the simulator and the expert are a larger share: sampler processes step the
    # environments (two at a time) and plan while the forward runs
    (root.parent / f"{root.name}-k2").mkdir()
    rk = trained_rate_batched(
        ENVS, root.parent / f"{root.name}-k2", samplers=2, threads=torch.get_num_threads(), amp=True
    )
    b.compare(f"{name}_samplers2_vs_2workers", rk, r2, "agent-steps/s (goal ratio >= 2)")
    b.compare(f"{name}_samplers2_vs_ceiling", rk, ceil_a, "agent-steps/s (its bfloat16 ceiling)")
    b.compare(f"{name}_samplers2_vs_in_process", rk, ra, "agent-steps/s")


def main() -> None:
    b = Bench("train")
    b.report("loadavg_1min_start", loadavg(), "runnable processes (2 cores)")
    ceil1, best1 = ceiling()
    b.report("ceiling_cnn_sync_fwd_bwd_1core", ceil1, "agent-steps/s (mean of rollouts)")
    b.report("ceiling_cnn_sync_fwd_bwd_1core_best", best1, "agent-steps/s (best rollout)")
    with tempfile.TemporaryDirectory() as tmp:
        if not QUICK:
            b.compare("null_env_1worker", null_env_rate(CAP), ceil1, "agent-steps/s")
            r1, _ = trained_rate(1, Path(tmp))
            b.compare("furnlift_cnn_sync_1worker", r1, ceil1, "agent-steps/s")
            conc2 = ceiling_concurrent(2)
            b.report("ceiling_cnn_sync_fwd_bwd_2procs_concurrent", conc2, "agent-steps/s")
        r2, _ = trained_rate(2, Path(tmp))
        b.compare("furnlift_cnn_sync_2workers", r2, 2 * ceil1, "agent-steps/s")
        # every CPU of the process is what `colman train --trainer batched` runs with (--threads 0, auto); 1 thread
        # leaves the second core to the simulator and the expert (with samplers)
        for threads in THREADS or sorted({1, os.cpu_count() or 1}):
            torch.set_num_threads(threads)
            tag = f"{threads}thread" + ("s" if threads > 1 else "")
            if SWEEP:
                one = batched_ceiling(1)
                for n in SWEEP:
                    b.compare(f"ceiling_batched{n}_fwd_bwd_{tag}_vs_batch1", batched_ceiling(n) if n != 1 else one, one,
                              "agent-steps/s (the model alone)")  # fmt: skip
            ceil_b = batched_ceiling(ENVS)
            b.report(f"ceiling_batched{ENVS}_fwd_bwd_{tag}", ceil_b, "agent-steps/s")
            (Path(tmp) / tag).mkdir()
            rb = trained_rate_batched(ENVS, Path(tmp) / tag, threads=threads)
            if PRIVATE:
                (Path(tmp) / f"{tag}-private").mkdir()
                rp = private_views(partial(trained_rate_batched, ENVS, Path(tmp) / f"{tag}-private", threads=threads))
                b.compare(f"furnlift_cnn_sync_batched{ENVS}_{tag}_pooled_vs_private_views", rb, rp, "agent-steps/s")
            b.compare(f"furnlift_cnn_sync_batched{ENVS}_{tag}_vs_2workers", rb, r2, "agent-steps/s (goal ratio >= 2)")
            b.compare(f"furnlift_cnn_sync_batched{ENVS}_{tag}_vs_ceiling", rb, ceil_b, "agent-steps/s (goal >= 0.8)")
            ri, ci = interleaved_batched(ENVS, Path(tmp) / f"{tag}-interleaved", threads)
            b.compare(f"furnlift_cnn_sync_batched{ENVS}_{tag}_vs_ceiling_interleaved", ri, ci,
                      "agent-steps/s (goal >= 0.8; a ceiling rollout after each of its rollouts)")  # fmt: skip
            for steps in (500, 200):
                b.report(
                    f"hours_100k_episodes_at_{steps}_agent_steps_batched{ENVS}_{tag}", 100_000 * steps / rb / 3600, "h"
                )
            if use_amp():
                amp_batched(b, Path(tmp) / f"{tag}-amp", tag, rb, r2)
            # the environments in sampler processes; the same episodes and numbers (tests/unit/test_rl_samplers.py)
            for k in (1, 2) if threads == 1 else (2,):
                (Path(tmp) / f"{tag}-k{k}").mkdir()
                rk = trained_rate_batched(ENVS, Path(tmp) / f"{tag}-k{k}", samplers=k, threads=threads)
                name = f"furnlift_cnn_sync_batched{ENVS}_{tag}_samplers{k}"
                b.compare(f"{name}_vs_2workers", rk, r2, "agent-steps/s (goal ratio >= 2)")
                b.compare(f"{name}_vs_ceiling", rk, ceil_b, "agent-steps/s (goal >= 0.8)")
                b.compare(f"{name}_vs_in_process", rk, rb, "agent-steps/s")
                b.report(f"hours_100k_episodes_at_200_agent_steps_batched{ENVS}_{tag}_samplers{k}",
                         100_000 * 200 / rk / 3600, "h")  # fmt: skip
        if QUICK:
            b.report("loadavg_1min_end", loadavg(), "runnable processes (2 cores)")
            report_whole(b)
            b.save()
            return
        b.compare("furnlift_cnn_sync_2workers_vs_concurrent", r2, conc2, "agent-steps/s")
        # the same without the expert (imitation off): what the trainer and simulator cost without its planning
        r1x, _ = trained_rate(1, Path(tmp), expert=False)
        b.compare("furnlift_cnn_sync_1worker_no_expert", r1x, ceil1, "agent-steps/s")
        r2x, _ = trained_rate(2, Path(tmp), expert=False)
        b.compare("furnlift_cnn_sync_2workers_no_expert", r2x, 2 * ceil1, "agent-steps/s")
        b.compare("furnlift_cnn_sync_2workers_no_expert_vs_concurrent", r2x, conc2, "agent-steps/s")
    b.report("loadavg_1min_end", loadavg(), "runnable processes (2 cores)")
    b.report("hours_100k_episodes_at_500_agent_steps", 100_000 * 500 / r2 / 3600, "h (2 workers, episodes at the cap)")
    b.report("hours_100k_episodes_at_200_agent_steps", 100_000 * 200 / r2 / 3600, "h (2 workers)")
    b.report("hours_100k_episodes_at_500_agent_steps_no_expert", 100_000 * 500 / r2x / 3600, "h (2 workers, no expert)")
    report_whole(b)
    b.save()


if __name__ == "__main__":
    main()
