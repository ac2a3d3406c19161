"""``colman eval --compare RUN ...``: several runs side by side, in the layout of the paper's Tables I and II.

An eval run (``results.json``) gives its means with 95% CI; a training run gives its last ``train/*`` means
(the paper's Table I reports training values) and its last validation round ``val/*`` (Table II).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Group

from colman.errors import ColmanError
from colman.evaluation.plots import run_label
from colman.tablefit import fit_tables, fold_ci
from colman.tracking.logger import read_metrics
from colman.tracking.run import read_run_config

COLUMNS = [
    ("md_spl", "MD-SPL ↑"),
    ("ep_length", "Ep len ↓"),
    ("final_distance", "Final dist ↓"),
    ("success", "Accuracy (success) ↑"),
    ("reward", "Reward ↑"),
]


def resolve_run(name: str, runs_dir: str | Path) -> Path:
    """A run directory given as a path or as a name in ``runs_dir``."""
    for cand in (Path(name), Path(runs_dir) / name):
        if (cand / "config.json").is_file():
            return cand
    raise ColmanError(f"no run {name!r} (looked for {name} and {Path(runs_dir) / name}); give a run directory or name")


def run_rows(run_dir: Path) -> list[dict[str, Any]]:
    """Rows {"run", "source", metric: (mean, ci or None)} of one run."""
    cfg = read_run_config(run_dir)
    label = run_label(run_dir)
    results = run_dir / "results.json"
    if results.is_file():
        res = json.loads(results.read_text(encoding="utf-8"))
        allbin = res.get("summary", {}).get("all", {})
        row: dict[str, Any] = {"run": label, "source": f"eval {res.get('split', '?')} ({res.get('episodes', '?')} ep)"}
        for key, _ in COLUMNS:
            v = allbin.get(key)
            row[key] = (v.get("mean"), v.get("ci")) if isinstance(v, dict) else None
        return [row]
    if cfg.get("kind") != "train":
        raise ColmanError(f"run {run_dir} has no results.json and is not a training run; nothing to compare")
    last: dict[str, tuple[int, dict[str, Any]]] = {}
    for r in read_metrics(run_dir):
        for prefix in ("train", "val"):
            if any(k.startswith(prefix + "/") for k in r):
                last[prefix] = (int(r["step"]), r)
    rows = []
    log_every = int((cfg.get("configs", {}).get("train") or {}).get("log_every", 0) or 0)
    for prefix in ("train", "val"):
        if prefix in last:
            step, r = last[prefix]
            row = {"run": label, "source": f"{prefix} @ {step} ep"}
            window = r.get("window") if prefix == "train" else None
            if isinstance(window, int) and window < log_every:  # the run's last, partial log window
                row["source"] += f" (mean of last {window})"
            for key, _ in COLUMNS:
                v = r.get(f"{prefix}/{key}")
                row[key] = None if v is None else (float(v), None)
            rows.append(row)
    return rows


def compare_runs(names: Sequence[str], runs_dir: str | Path) -> list[dict[str, Any]]:
    return [row for n in names for row in run_rows(resolve_run(n, runs_dir))]


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    mean, ci = v
    if mean is None:
        return "-"
    text = f"{mean:.4g}"
    return text if ci is None or ci != ci else f"{text} ± {ci:.2g}"


def compare_table(rows: Sequence[dict[str, Any]], width: int = 100_000) -> Any:
    """The rows as rich tables within ``width`` columns (CIs fold under the means, then the metrics split)."""
    headers = ["Experiment", "Values", *(title for _, title in COLUMNS)]
    cells = [[r["run"], r["source"], *(_cell(r.get(k)) for k, _ in COLUMNS)] for r in rows]
    title = "Runs side by side (Tables I/II layout; eval rows: mean ± 95% CI)"
    merged = (["Experiment / values", *headers[2:]], [[f"{c[0]}\n{c[1]}", *c[2:]] for c in cells], 1)
    fold = lambda rs: fold_ci(rs, keys=1 if rs and len(rs[0]) < len(headers) else 2, sep=" ± ")  # noqa: E731
    ends = [True] * len(cells)  # a rule between runs: each run takes two lines once folded
    return Group(*fit_tables(title, headers, cells, width, keys=2, ends=ends, fold=fold, narrow=merged))
