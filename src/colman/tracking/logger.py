"""Metric logging: one JSONL line per log call plus TensorBoard scalars, both in the run directory.

Keys are namespaced like the paper's curves: ``train/success``, ``val/md_spl``, ``loss/policy``, ``perf/steps_per_s``.
The JSONL file is append-only and flushed per line, so a killed job loses at most the line being written;
readers skip a torn last line.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any


class MetricLogger:
    def __init__(self, run_dir: str | Path, *, tensorboard: bool = True) -> None:
        self.dir = Path(run_dir)
        self.jsonl_path = self.dir / "metrics.jsonl"
        self._fh = open(self.jsonl_path, "a", encoding="utf-8")  # noqa: SIM115 - kept open for the run
        self._tb_enabled = tensorboard
        self._tb: Any = None

    @property
    def tensorboard(self) -> Any:
        """The TensorBoard SummaryWriter (created on first use; its import is slow)."""
        if self._tb is None and self._tb_enabled:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(log_dir=str(self.dir / "tb"))
        return self._tb

    def log(self, step: int, metrics: Mapping[str, float], **extra: Any) -> None:
        """Record ``metrics`` (key -> number) at ``step`` (episodes for train/val, updates for loss)."""
        clean = {k: float(v) for k, v in metrics.items() if v is not None}
        row = {"step": int(step), "time": time.time(), **extra, **clean}
        self._fh.write(json.dumps(row) + "\n")
        self._fh.flush()
        tb = self.tensorboard
        if tb is not None:
            for k, v in clean.items():
                if math.isfinite(v):
                    tb.add_scalar(k, v, int(step))

    def flush(self) -> None:
        self._fh.flush()
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def read_metrics(path: str | Path) -> Iterator[dict[str, Any]]:
    """Rows of a metrics.jsonl file; a torn last line (killed writer) is skipped."""
    p = Path(path)
    if p.is_dir():
        p = p / "metrics.jsonl"
    if not p.exists():
        return
    with open(p, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                yield json.loads(line)
            except json.JSONDecodeError:
                continue
