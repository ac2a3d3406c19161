"""Views of an :class:`~colman.tracking.emissions_report.EmissionsReport`: rich table, CSV, Markdown, JSON, bar chart.

Kept apart from the reading and adding up (:mod:`colman.tracking.emissions_report`): these only lay out numbers
that are already summed, so every format shows the same figures.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from rich.console import Console

from colman.errors import ConfigError
from colman.tablefit import fit_tables
from colman.tracking.atomic import atomic_write_bytes
from colman.tracking.emissions_report import (
    CAR_FACTOR_SOURCE,
    FORMATS,
    PLOT_SUFFIXES,
    EmissionsReport,
    RunEmissions,
    Totals,
    group_key,
    group_title,
)

# ---- formats ---------------------------------------------------------------------------------------------------
_COLUMNS = ("Run", "Experiment", "Hours", "CPU kWh", "GPU kWh", "RAM kWh", "kWh", "kg CO2eq", "Car km")


def _num(x: float) -> str:
    if x == 0:
        return "0"
    if abs(x) >= 100:
        return f"{x:,.0f}"
    if abs(x) >= 0.01:
        return f"{x:.3g}"
    return f"{x:.2e}"


def _cells(t: Totals, factor: float) -> list[str]:
    return [_num(v) for v in (t.hours, t.cpu_kwh, t.gpu_kwh, t.ram_kwh, t.kwh, t.kg_co2eq, t.kg_co2eq / factor)]


def factor_note(report: EmissionsReport) -> str:
    return f"Car km = kg CO2eq / {report.car_kg_per_km:.4g} kg CO2 per km ({CAR_FACTOR_SOURCE})"


def distributed_note(report: EmissionsReport) -> str | None:
    """The footnote for `train --distributed` runs, whose figures are rank 0's node only (None when there are none)."""
    names = [r.name for _, runs, _ in report.groups() for r in runs if r.distributed]
    if not names:
        return None
    return (
        f"Distributed training runs ({', '.join(names)}): measured on rank 0's node only; other nodes are not included"
    )


def to_json(report: EmissionsReport) -> dict[str, Any]:
    f = report.car_kg_per_km

    def run(r: RunEmissions) -> dict[str, Any]:
        return {
            "run": r.name,
            "path": str(r.path),
            "kind": r.kind,
            "experiment": r.experiment,
            "group": r.group,
            "sessions": r.sessions,
            "countries": list(r.countries),
            "distributed": r.distributed,
            **r.totals.as_dict(f),
        }

    return {
        "car_kg_co2eq_per_km": f,
        "car_factor_source": CAR_FACTOR_SOURCE,
        "runs": [run(r) for _, runs, _ in report.groups() for r in runs],
        "groups": [
            {"group": g, "title": group_title(g), "runs": [r.name for r in runs], **t.as_dict(f)}
            for g, runs, t in report.groups()
        ],
        "total": report.total.as_dict(f),
        "skipped": [{"path": str(s.path), "reason": s.reason} for s in report.skipped],
    }


def to_csv(report: EmissionsReport) -> str:
    """One row per run (no total row, so that summing a column gives the total)."""
    buf = io.StringIO()
    fields = [
        "group",
        "run",
        "experiment",
        "kind",
        "sessions",
        "hours",
        "cpu_kwh",
        "gpu_kwh",
        "ram_kwh",
        "kwh",
        "kg_co2eq",
        "car_km",
        "countries",
        "distributed",
        "path",
    ]
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for row in to_json(report)["runs"]:
        w.writerow({**row, "countries": " ".join(row["countries"])})
    return buf.getvalue()


def to_markdown(report: EmissionsReport) -> str:
    lines = ["| " + " | ".join(_COLUMNS) + " |", "|" + "|".join([":---"] * 2 + ["---:"] * 7) + "|"]
    blank = [""] * (len(_COLUMNS) - 1)
    for g, runs, _ in report.groups():
        lines.append("| " + " | ".join([f"**{group_title(g)}**", *blank]) + " |")
        for r in runs:
            lines.append("| " + " | ".join([r.name, r.experiment, *_cells(r.totals, report.car_kg_per_km)]) + " |")
    lines.append("| " + " | ".join(["**Total**", "", *_cells(report.total, report.car_kg_per_km)]) + " |")
    dist = distributed_note(report)
    return "\n".join(lines) + f"\n\n{factor_note(report)}\n" + (f"\n{dist}\n" if dist else "")


def _merged_name(name: str, experiment: str) -> str:
    """Run and experiment in one cell: the experiment where it is the run's name (CNN-D for cnn-d), the name
    where it starts with the experiment (eval-...), else both on two lines."""
    if not experiment or name.lower().startswith(experiment.lower()):
        return experiment if experiment.lower() == name.lower() else name
    return f"{name}\n{experiment}"


def to_table(report: EmissionsReport, width: int = 120) -> str:
    """The rich table within ``width`` columns: an all-zero GPU column is dropped (said below the table), then
    Run and Experiment share a column, then the figures split over several tables; no name or number is cut."""
    rows: list[list[str]] = []
    ends: list[bool] = []
    styles: list[str | None] = []
    for g, runs, _ in report.groups():
        rows.append([group_title(g)] + [""] * (len(_COLUMNS) - 1))
        ends.append(False)
        styles.append("bold")
        for r in runs:
            rows.append([r.name, r.experiment, *_cells(r.totals, report.car_kg_per_km)])
            ends.append(False)
            styles.append(None)
        ends[-1] = True
    rows.append(["Total", "", *_cells(report.total, report.car_kg_per_km)])
    ends.append(False)
    styles.append("bold")
    headers = list(_COLUMNS)
    notes = []
    gpu = headers.index("GPU kWh")
    if all(r[gpu] in ("0", "") for r in rows):
        headers.pop(gpu)
        rows = [r[:gpu] + r[gpu + 1 :] for r in rows]
        notes.append("GPU kWh: 0 for every run (no GPU measured); the column is left out")
    merged = (
        ["Run / experiment", *headers[2:]],
        [[_merged_name(r[0], r[1]), *r[2:]] for r in rows],
        1,
    )
    tables = fit_tables("Run time and measured emissions (CodeCarbon)", headers, rows, width, keys=2, ends=ends,
                        styles=styles, narrow=merged)  # fmt: skip
    console = Console(file=io.StringIO(), width=width, color_system=None, legacy_windows=False)
    for t in tables:
        console.print(t)
    for line in [*notes, factor_note(report), distributed_note(report)]:
        if line:
            console.print(line, highlight=False)  # wrapped at the width, like the tables
    return console.file.getvalue()  # type: ignore[attr-defined]


def format_report(report: EmissionsReport, fmt: str, *, width: int = 120) -> str:
    if fmt == "json":
        return json.dumps(to_json(report), indent=2) + "\n"
    if fmt == "csv":
        return to_csv(report)
    if fmt == "markdown":
        return to_markdown(report)
    if fmt == "table":
        return to_table(report, width)
    raise ConfigError(f"--format {fmt!r} is not one of {', '.join(FORMATS)}; pass one of those")


# ---- plot ------------------------------------------------------------------------------------------------------
def _plot_label(r: RunEmissions) -> str:
    """The experiment name (Table III's CNN-D), with the run's own name where it says more."""
    if r.experiment.lower() == r.name.lower() or r.name.lower().startswith(r.experiment.lower()):
        return r.experiment if r.experiment.lower() == r.name.lower() else r.name
    return f"{r.experiment} ({r.name})"


def plot_report(report: EmissionsReport, path: str | Path) -> Path:
    """Write :func:`emissions_figure` to ``path`` (.png, .pdf or .svg), atomically."""
    out = Path(path)
    if out.suffix.lower() not in PLOT_SUFFIXES:
        raise ConfigError(f"--plot {out} must end in {', '.join(PLOT_SUFFIXES)}")
    fig = emissions_figure(report)
    buf = io.BytesIO()
    fig.savefig(buf, format=out.suffix.lower().lstrip("."), dpi=150)
    atomic_write_bytes(out, buf.getvalue())
    return out


#: Units of the car axis, largest first: the first in which the axis reaches 1 (a short run's grams of CO2 are
#: millimetres of driving, whose km ticks would read 0.000025, 0.000050, ... and run together).
CAR_UNITS = (("km", 1.0), ("metres", 1e3), ("millimetres", 1e6))


def _car_axis(ax: Any, kg_per_km: float, kg_top: float) -> None:
    """The distance an average combustion-engine car drives for the same CO2, on top of the kg axis (0..kg_top)."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator  # start-up time: matplotlib loads only to draw

    unit, per_km = next((u for u in CAR_UNITS if kg_top / kg_per_km * u[1] >= 1), CAR_UNITS[-1])
    car = ax.secondary_xaxis("top", functions=(lambda kg: kg / kg_per_km * per_km, lambda d: d / per_km * kg_per_km))
    car.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 5, 10]))
    car.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    car.set_xlabel(f"{unit} of an average ICE car", fontsize="small")


def emissions_figure(report: EmissionsReport) -> Any:
    """Horizontal bars, one row per run (so names never overlap, at 1 run or 100): energy by component (left) and
    kg CO2eq by group with car km on a second axis (right); each bar carries its value, so a run far smaller than
    the others still shows its figure; the legends sit below the panels, never over a bar."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # start-up time: matplotlib loads only to draw
    from matplotlib.figure import Figure  # start-up time: matplotlib loads only to draw
    from matplotlib.ticker import MaxNLocator  # start-up time: matplotlib loads only to draw

    ordered = [(g, r) for g, runs, _ in report.groups() for r in runs]
    labels = [_plot_label(r) for _, r in ordered]
    ys = list(range(len(ordered)))
    fig = Figure(figsize=(12.0, 2.4 + 0.34 * len(ordered)), layout="constrained")
    FigureCanvasAgg(fig)
    ax_e, ax_c = fig.subplots(1, 2, sharey=True)
    left = [0.0] * len(ordered)
    for i, (attr, name) in enumerate((("cpu_kwh", "CPU"), ("gpu_kwh", "GPU"), ("ram_kwh", "RAM"))):
        vals = [getattr(r.totals, attr) for _, r in ordered]
        if not any(vals):  # no such meter (no GPU): no empty bars
            continue
        ax_e.barh(ys, vals, left=left, label=name, color=f"C{i}", height=0.7)
        left = [b + v for b, v in zip(left, vals, strict=True)]
    for y, total in zip(ys, left, strict=True):
        ax_e.annotate(_num(total), (total, y), xytext=(3, 0), textcoords="offset points", va="center", fontsize="small")
    ax_e.set_xlabel("energy (kWh)")
    ax_e.set_title("Energy by component")
    groups = sorted({g for g, _ in ordered}, key=group_key)
    colours = {g: f"C{i + 3}" for i, g in enumerate(groups)}  # C0-C2 are the energy components
    for g in groups:
        idx = [i for i, (gg, _) in enumerate(ordered) if gg == g]
        ax_c.barh(idx, [ordered[i][1].totals.kg_co2eq for i in idx], color=colours[g], label=group_title(g), height=0.7)
    for y, (_, r) in zip(ys, ordered, strict=True):
        kg = r.totals.kg_co2eq
        ax_c.annotate(_num(kg), (kg, y), xytext=(3, 0), textcoords="offset points", va="center", fontsize="small")
    ax_c.set_xlabel("kg CO2eq")
    ax_c.set_title("Emissions")
    kg_max = max((r.totals.kg_co2eq for _, r in ordered), default=0.0)
    _car_axis(ax_c, report.car_kg_per_km, 1.22 * kg_max if kg_max > 0 else 1.0)
    ax_e.set_yticks(ys, labels, fontsize="small")
    ax_e.invert_yaxis()  # Table III's order, top to bottom
    for ax, top in ((ax_e, max(left, default=0.0)), (ax_c, kg_max)):
        ax.set_xlim(0, 1.22 * top if top > 0 else 1.0)  # room for the value labels
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 5, 10]))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 4))  # 0.00012 kWh: ticks 0..1.2, "1e-4" at the end
        ax.grid(axis="x", alpha=0.3)
        ax.set_axisbelow(True)
    handles, names = [], []
    for ax in (ax_e, ax_c):
        h, n = ax.get_legend_handles_labels()
        handles += h
        names += n
    if handles:  # one legend below both panels (energy components, then run groups), never over a bar
        fig.legend(handles, names, loc="outside lower center", ncol=len(names), fontsize="small", frameon=False)
    return fig
