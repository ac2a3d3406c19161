"""Evaluation summaries as tables: a rich table like the paper's Tables I/II, CSV rows, Markdown."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from typing import Any

from rich.console import Group

from colman.tablefit import fit_tables, fold_ci
from colman.tasks.metrics import BINS, METRICS, OPTIONAL_METRICS

#: Columns of the printed table (the paper's five, then the counters).
TABLE_KEYS = (
    "md_spl",
    "ep_length",
    "final_distance",
    "success",
    "reward",
    "missed_pickups",
    "failed_pickups",
    "failed_actions",
)
_LABELS = {k: (label, up) for k, label, up in METRICS + OPTIONAL_METRICS}
_SHORT = {"missed_pickups": "Missed", "failed_pickups": "Failed pick", "failed_actions": "Failed act"}


def _fmt(v: float, key: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if key == "ep_length":
        return f"{v:.1f}"
    return f"{v:.3f}"


def cell(entry: Mapping[str, Any], key: str) -> str:
    m = entry.get(key)
    if not m:
        return "-"
    if entry.get("n", 0) == 0:
        return "-"
    ci = m.get("ci")
    if ci is None or ci != ci:  # one episode: no interval
        return _fmt(m["mean"], key)
    return f"{_fmt(m['mean'], key)}±{_fmt(ci, key)}"


def rich_table(summary: Mapping[str, Mapping[str, Any]], title: str, width: int = 100_000) -> Any:
    """One row per difficulty bin (all, easy, medium, hard), mean ± 95% CI per metric, within ``width`` columns:
    the CI folds under its mean, then the metrics split over several tables (a rich Group), never a cut number."""
    keys = [k for k in TABLE_KEYS if k in summary["all"]] + [k for k, _, _ in OPTIONAL_METRICS if k in summary["all"]]
    headers = ["Episodes", "n"]
    for k in keys:
        label, up = _LABELS[k]
        headers.append(f"{_SHORT.get(k, label)}{'↑' if up else '↓'}")
    rows = [[b, str(summary[b]["n"]), *[cell(summary[b], k) for k in keys]] for b in BINS]
    tables = fit_tables(title, headers, rows, width, keys=2, ends=[b == "all" for b in BINS],
                        fold=lambda rs: fold_ci(rs, keys=2))  # fmt: skip
    return Group(*tables)


def csv_text(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """CSV with one row per bin and metric: bin, metric, n, mean, ci95."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["bin", "metric", "n", "mean", "ci95"])
    for b in BINS:
        e = summary[b]
        for k, v in e.items():
            if k == "n":
                continue
            w.writerow([b, k, e["n"], repr(float(v["mean"])), repr(float(v["ci"]))])
    return buf.getvalue()


def markdown(summary: Mapping[str, Mapping[str, Any]]) -> str:
    keys = [k for k in TABLE_KEYS if k in summary["all"]]
    head = "| Episodes | n | " + " | ".join(_LABELS[k][0] for k in keys) + " |"
    rule = "|---|---:|" + "---:|" * len(keys)
    rows = [f"| {b} | {summary[b]['n']} | " + " | ".join(cell(summary[b], k) for k in keys) + " |" for b in BINS]
    return "\n".join([head, rule, *rows]) + "\n"
