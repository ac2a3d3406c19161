"""bench/learn.py's view of its training runs: how long each has trained, and what share of its core it had.

A run may be trained in several jobs (stopped, then continued with ``--resume`` later, perhaps days later): its
training minutes at a wall-clock time are the time since its first launch less the pauses between
its jobs, read from its ``metrics.jsonl`` (each job starts with a ``start`` or ``resume`` row) and its checkpoint
files (a job's last sign of life is its last row or the last checkpoint it wrote).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path


def tree_cpu_seconds(pid: int) -> float | None:
    """CPU seconds (user + system) a process and its descendants have used so far, read from Linux's /proc (its
    waited-for children included); None where /proc cannot say."""
    tick = os.sysconf("SC_CLK_TCK")
    parent: dict[int, int] = {}
    used: dict[int, float] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue  # gone meanwhile
        child = int(stat.parent.name)
        parent[child] = int(fields[1])
        used[child] = sum(int(fields[i]) for i in (11, 12, 13, 14)) / tick  # utime stime cutime cstime
    if pid not in used:
        return None
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        total += used.get(p, 0.0)
        todo += [c for c, pp in parent.items() if pp == p]
    return total


def _signs(run: Path) -> list[float]:
    """The wall-clock times the run left a trace: its log rows and its checkpoint files, in order."""
    path = run / "metrics.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []
    return sorted([r["time"] for r in rows if "time" in r] + [p.stat().st_mtime for p in
                  (run / "checkpoints").glob("*.pt")])  # fmt: skip


def trained_minutes(run: Path, launched: float) -> float:
    """The minutes the run has trained so far (to its last trace; a job stopped since then has not trained)."""
    signs = _signs(run)
    return minutes_at(run, launched)(signs[-1]) if signs else 0.0


def pauses(run: Path) -> list[tuple[float, float]]:
    """(end of a job, start of the next) for each pause between the run's jobs, in wall-clock seconds."""
    path = run / "metrics.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []
    starts = [r["time"] for r in rows if r.get("event") in ("start", "resume")]
    signs = _signs(run)
    out = []
    for s in starts[1:]:
        before = [t for t in signs if t < s]
        out.append((before[-1] if before else s, s))
    return out


def minutes_at(run: Path, launched: float) -> Callable[[float], float]:
    """The run's training minutes at a wall-clock time: since ``launched`` (its first launch) less its pauses."""
    gaps = pauses(run)

    def minutes(t: float) -> float:
        paused = sum(min(end, t) - start for start, end in gaps if start < t)
        return (t - launched - paused) / 60

    return minutes
