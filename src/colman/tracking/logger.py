"""Metric logging: one JSONL line per log call plus TensorBoard scalars, both in the run directory.

Keys are namespaced like the paper's curves: ``train/success``, ``val/md_spl``, ``loss/policy``, ``perf/steps_per_s``.
The JSONL file is append-only and flushed per line, so a killed job loses at most the line being written;
readers skip a torn line. A resumed job first rewinds to its checkpoint (:meth:`~MetricLogger.rewind`): the rows a killed
job logged after its last checkpoint are logged again by the resumed one, so they move to metrics.rewound.jsonl
(kept, not lost) and TensorBoard hides their events (``purge_step``); each step then has one row.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from colman.tracking.atomic import append_row, atomic_write_text


class MetricLogger:
    def __init__(self, run_dir: str | Path, *, tensorboard: bool = True) -> None:
        self.dir = Path(run_dir)
        self.jsonl_path = self.dir / "metrics.jsonl"
        _end_torn_line(self.jsonl_path)
        self._fh = _open_append(self.jsonl_path)
        self._tb_enabled = tensorboard
        self._tb: Any = None
        self._purge_step: int | None = None
        self._about: tuple[str, dict[str, Any], list[str]] | None = None
        #: Experiment trackers (colman.tracking.experiment) that get every row too.
        self.mirrors: list[Any] = []

    def describe(self, config_text: str, hparams: Mapping[str, Any], metrics: Sequence[str]) -> None:
        """Give TensorBoard the run's configuration: ``config_text`` (TOML) in the Text tab and ``hparams``
        (flat name -> value) in the HParams tab, against the scalar tags ``metrics``. Written with the first
        scalar (TensorBoard's import is slow: a run that logs nothing does not pay for it)."""
        self._about = (config_text, dict(hparams), list(metrics))
        if self._tb is not None:
            self._write_about()

    def _write_about(self) -> None:
        if self._about is None or self._tb is None:
            return
        # start-up time: the writer loads torch and TensorBoard
        from torch.utils.tensorboard.summary import hparams as hparams_summaries

        text, hp, metrics = self._about
        self._about = None
        self._tb.add_text("config", "\n".join("    " + line for line in text.splitlines()), 0)  # a code block
        clean = {k: v if isinstance(v, bool | int | float | str) else str(v) for k, v in hp.items() if v is not None}
        writer = self._tb._get_file_writer()
        for summary in hparams_summaries(clean, dict.fromkeys(metrics, 0.0)):
            writer.add_summary(summary)

    def rewind(self, step: int) -> int:
        """Move the rows logged after ``step`` (and torn lines) to metrics.rewound.jsonl; returns how many.

        For a resumed run, ``step`` is its checkpoint's: the rows after it belong to training that the
        checkpoint does not hold (the job was killed later), which the resumed run does again and logs again.
        The moved rows are appended (and synced) to metrics.rewound.jsonl before metrics.jsonl is replaced
        atomically, so no row is ever lost; TensorBoard's writer is opened with ``purge_step`` = step + 1.
        """
        self._fh.flush()
        keep, moved = [], []
        with open(self.jsonl_path, encoding="utf-8") as fh:
            for line in fh:
                if not line.strip():
                    continue
                try:
                    later = int(json.loads(line).get("step", 0)) > step
                except (json.JSONDecodeError, AttributeError, TypeError, ValueError):
                    later = True  # a torn line (a killed writer): kept with the moved rows, out of the metrics
                (moved if later else keep).append(line if line.endswith("\n") else line + "\n")
        if not moved:
            return 0
        with open(self.dir / "metrics.rewound.jsonl", "a", encoding="utf-8") as out:
            out.writelines(moved)
            out.flush()
            os.fsync(out.fileno())
        self._fh.close()
        atomic_write_text(self.jsonl_path, "".join(keep))
        self._fh = _open_append(self.jsonl_path)
        self._purge_step = step + 1
        if self._tb is not None:  # opened already: reopen it with the purge
            self._tb.close()
            self._tb = None
        return len(moved)

    @property
    def tensorboard(self) -> Any:
        """The TensorBoard SummaryWriter (created on first use; its import is slow)."""
        if self._tb is None and self._tb_enabled:
            from torch.utils.tensorboard import SummaryWriter  # start-up time: the writer loads torch and TensorBoard

            self._tb = SummaryWriter(log_dir=str(self.dir / "tb"), purge_step=self._purge_step)
            self._write_about()
        return self._tb

    def log(self, step: int, metrics: Mapping[str, float], **extra: Any) -> None:
        """Record ``metrics`` (key -> number) at ``step`` (training episodes, for every key of a training run)."""
        clean = {k: float(v) for k, v in metrics.items() if v is not None}
        row = {"step": int(step), "time": time.time(), **extra, **clean}
        append_row(self._fh, self.jsonl_path, (json.dumps(row) + "\n").encode("utf-8"))
        tb = self.tensorboard
        if tb is not None:
            for k, v in clean.items():
                if math.isfinite(v):
                    tb.add_scalar(k, v, int(step))
        for mirror in self.mirrors:
            mirror.log(int(step), {k: v for k, v in clean.items() if math.isfinite(v)})

    def flush(self) -> None:
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        while self.mirrors:
            self.mirrors.pop().close()
        if not self._fh.closed:
            self._fh.close()
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def _open_append(path: Path) -> Any:
    """The log file, unbuffered: each row goes to the file in one write (nothing is left in a buffer to fail later)."""
    return open(path, "ab", buffering=0)  # noqa: SIM115 - kept open for the run


def _end_torn_line(path: Path) -> None:
    """End a torn last line (a writer killed mid-line) so the next row does not glue onto it and become unreadable."""
    try:
        with open(path, "rb+") as fh:
            size = fh.seek(0, os.SEEK_END)
            if size:
                fh.seek(size - 1)
                if fh.read(1) != b"\n":
                    fh.write(b"\n")
    except FileNotFoundError:
        pass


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
