"""Shared helpers for benchmarks: print ``bench NAME: VALUE UNIT`` lines and save bench/results/NAME.json.

Benchmarks measure; they never assert speed. Where a baseline exists it is measured in the same run and
reported with the ratio, so a figure always comes with what it is compared against.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


class Bench:
    """Collects the figures of one benchmark script; ``save()`` writes bench/results/NAME.json."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.figures: list[dict[str, Any]] = []
        self.started = time.time()

    def report(self, key: str, value: float, unit: str, **extra: Any) -> None:
        full = key if key.startswith(self.name) else f"{self.name}.{key}"
        print(f"bench {full}: {value:.6g} {unit}", flush=True)
        self.figures.append({"name": full, "value": float(value), "unit": unit, **extra})

    def compare(self, key: str, value: float, baseline: float, unit: str, **extra: Any) -> None:
        """Report a figure, its baseline measured in the same run, and value / baseline."""
        self.report(key, value, unit, **extra)
        self.report(f"{key}.baseline", baseline, unit)
        self.report(f"{key}.ratio", value / baseline if baseline else float("nan"), "x")

    def save(self) -> Path:
        RESULTS.mkdir(parents=True, exist_ok=True)
        out = RESULTS / f"{self.name}.json"
        meta = {
            "name": self.name,
            "machine": machine(),
            "seconds": time.time() - self.started,
            "figures": self.figures,
        }
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(meta, indent=2) + "\n")
        os.replace(tmp, out)
        return out


def machine() -> dict[str, Any]:
    """What the figures were measured on: ratios between machines differ (a 2-core AVX2 host and a 2-core AVX-512
    host give the batched learner different gains over batch 1), so every result names its CPU."""
    out: dict[str, Any] = {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()}
    try:
        with open("/proc/cpuinfo") as fh:
            out["cpu"] = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), None)
    except OSError:
        out["cpu"] = platform.processor() or None
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch"] = torch.__version__
        out["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
        try:  # AMX / AVX512-BF16: what --amp gains on the CPU
            out["cpu_bf16"] = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):
            out["cpu_bf16"] = False
    return out


def timeit(fn, *, repeat: int = 5, number: int = 1, warmup: int = 1) -> float:
    """Best (minimum) seconds per call of ``fn`` over ``repeat`` rounds of ``number`` calls."""
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best
