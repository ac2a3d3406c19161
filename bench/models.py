"""Model throughput at the A3C batch shape (B = 1 environment, A = 2 agents) on a 2-core machine.

Mostly 1 thread per process, which is how A3C uses 2 cores (2 workers, OMP_NUM_THREADS=1, one thread each); a
few figures with 2 threads in one process. On a machine shared with other jobs the 2-thread figures collapse
(OpenMP threads wait for a descheduled sibling); the 1-minute load average is recorded with the figures.

Figures (joint steps per second; one joint step = both agents' frames through the model):
- forward: acting without gradients (evaluation, expert-driven DAgger steps);
- forward+backward: a rollout of T joint steps with the graph kept, then one backward of an A3C-style loss
  (truncated BPTT as in training); T = 50 for the CNN, 5 for CLIP (a frozen ViT-B-32 costs tens of ms per frame);
- the CLIP encoder cache: the same frames seen again (a revisited view, Pass/blocked steps) vs encoding them anew,
  measured on the same model in the same run;
- B = 16 evaluation throughput for the CNN SYNC model.
Times are the best of 3 passes (uncached CLIP: one pass, since a second pass would hit the cache).
CLIP is ViT-B-32 with random weights (the speed is the same as with trained weights). Nothing is asserted.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

from _common import Bench  # noqa: E402
from colman.config import ModelConfig  # noqa: E402
from colman.policies import build_model, count_parameters, entropy, log_prob, parameter_table, sample  # noqa: E402

THREADS = 2
QUICK = os.environ.get("COLMAN_BENCH_QUICK") == "1"  # smoke mode for CI: tiny repeat counts


def frames_for(model: torch.nn.Module, n: int, batch: int = 1, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    s = model.input_size
    return [torch.randint(0, 256, (batch, 2, s, s, 3), dtype=torch.uint8, generator=g) for _ in range(n)]


def rollout_seconds(model: torch.nn.Module, frames: list[torch.Tensor]) -> float:
    """One training segment: T forward steps with grad, an A3C-style loss, backward. Returns seconds."""
    gen = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    state = model.initial_state(1)
    loss = torch.zeros(())
    for f in frames:
        out = model(f, state)
        state = out.state
        s = sample(out, gen)
        adv = torch.randn(1, 2, generator=gen)
        loss = loss - (log_prob(out, s.actions, s.component) * adv).sum() - 0.01 * entropy(out).sum()
        loss = loss + 0.5 * out.values.pow(2).sum()
    model.zero_grad(set_to_none=True)
    loss.backward()
    return time.perf_counter() - t0


def forward_rate(model: torch.nn.Module, frames: list[torch.Tensor], repeat: int = 3, warm: bool = True) -> float:
    """Joint steps per second of a no-grad forward over ``frames`` (state carried): best of ``repeat`` passes."""

    def run() -> None:
        state = model.initial_state(frames[0].shape[0])
        with torch.no_grad():
            for f in frames:
                state = model(f, state).state

    if warm:
        run()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return len(frames) / best


def main() -> None:
    torch.manual_seed(0)
    bench = Bench("models")
    bench.report("loadavg_1min", os.getloadavg()[0], "runnable tasks (other work on the machine)")
    for head, n in parameter_table().items():
        bench.report(f"params.cnn_{head}", n, "parameters")
    rep = 1 if QUICK else 3

    # 1 thread per process is what each A3C worker uses (2 workers on 2 cores); 2 threads = one process on both cores
    torch.set_num_threads(1)
    for head in ("marginal", "sync", "central"):
        model = build_model(ModelConfig(head=head))
        fr = frames_for(model, 50)
        bench.report(f"cnn_{head}.forward_1t", forward_rate(model, fr[:20], rep), "joint steps/s")
        secs = min(rollout_seconds(model, fr) for _ in range(rep))
        bench.report(f"cnn_{head}.forward_backward_T50_1t", len(fr) / secs, "joint steps/s")
    model = build_model(ModelConfig(head="sync"))
    bench.report(
        "cnn_sync.forward_B16_1t", 16 * forward_rate(model, frames_for(model, 5, batch=16), rep), "env steps/s"
    )
    torch.set_num_threads(THREADS)
    bench.report("cnn_sync.forward_2t", forward_rate(model, frames_for(model, 20), rep), "joint steps/s")

    steps = 3 if QUICK else 5
    for name, cfg in (
        ("clip_sync", ModelConfig(head="sync", encoder="clip")),
        ("clip_text_sync", ModelConfig(head="sync", encoder="clip", text=True)),
    ):
        torch.set_num_threads(1)
        t0 = time.perf_counter()
        model = build_model(cfg)
        bench.report(f"{name}.build_1t", time.perf_counter() - t0, "s")
        bench.report(f"params.{name}", count_parameters(model), "parameters (CLIP excluded: frozen)")
        fr = frames_for(model, steps, seed=1)
        model.encoder.cache.max_entries = 0  # every frame new: the uncached cost
        uncached = forward_rate(model, fr, repeat=1, warm=False)
        secs = rollout_seconds(model, fr)
        bench.report(f"{name}.forward_backward_T{steps}_1t", steps / secs, "joint steps/s")
        model.encoder.cache.max_entries = 65536
        model.encoder.cache.reset_stats()
        cached = forward_rate(model, fr, repeat=rep)  # the warm-up pass fills the cache; timed passes are all hits
        bench.report(f"{name}.forward_1t", uncached, "joint steps/s")
        bench.compare(f"{name}.forward_cached_repeated_frames_1t", cached, uncached, "joint steps/s")
        bench.report(f"{name}.cache_hit_rate", model.encoder.cache.hit_rate, "fraction")
    torch.set_num_threads(THREADS)
    model.encoder.cache.max_entries = 0
    bench.report("clip_text_sync.forward_2t", forward_rate(model, fr, repeat=1, warm=False), "joint steps/s")
    print(f"saved {bench.save()}")


if __name__ == "__main__":
    main()
