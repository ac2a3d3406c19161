"""The paper's Figures 5-7: metric curves over training episodes, read from the runs' ``metrics.jsonl``.

- Figure 5 (dynamic-scene runs): (a) accuracy (b) episode length (c) final distance (d) MD-SPL (e) reward (f) A3C loss;
- Figure 6 (all runs): (a) accuracy (b) episode length (c) final distance (d) reward (e) MD-SPL;
- Figure 7: validation accuracy.

Train curves use the ``train/*`` means the trainer logs every ``log_every`` episodes, smoothed with a trailing
moving average (``smooth`` points; TensorBoard-style smoothing is what the paper's curves show); validation
curves use ``val/*``. Runs are labelled with the paper's experiment names (CNN-D, CLIP-D-WT, ...).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from colman.tracking.atomic import atomic_write_bytes
from colman.tracking.logger import read_metrics
from colman.tracking.run import read_run_config

FIG5 = [
    ("train/success", "(a) accuracy"),
    ("train/ep_length", "(b) episode length"),
    ("train/final_distance", "(c) final distance (m)"),
    ("train/md_spl", "(d) MD-SPL"),
    ("train/reward", "(e) reward"),
    ("loss/a3c", "(f) A3C loss"),
]
FIG6 = [
    ("train/success", "(a) accuracy"),
    ("train/ep_length", "(b) episode length"),
    ("train/final_distance", "(c) final distance (m)"),
    ("train/reward", "(d) reward"),
    ("train/md_spl", "(e) MD-SPL"),
]
FIG7 = [("val/success", "accuracy (validation)")]


def run_label(run_dir: Path) -> str:
    from colman.rl.session import default_run_name  # start-up time: rl.session loads torch

    try:
        cfg = read_run_config(run_dir)
        if "model" not in cfg.get("configs", {}):  # an eval run: its own name says what it scored
            return run_dir.name
        from colman.evaluation.checkpoint_agent import configs_of_checkpoint  # start-up time: torch

        name = default_run_name(configs_of_checkpoint({"configs": cfg.get("configs", {})}))
        return f"{name} ({run_dir.name})" if name and name not in run_dir.name else run_dir.name
    except Exception:  # a label is never worth failing a plot for
        return run_dir.name


def curves(run_dir: Path, keys: Sequence[str]) -> dict[str, tuple[list[int], list[float]]]:
    """{key: (episodes, values)} for the keys found in the run's metric log (``loss/a3c`` = policy+value+entropy)."""
    out: dict[str, tuple[list[int], list[float]]] = {k: ([], []) for k in keys}
    for row in read_metrics(run_dir):
        step = int(row.get("step", 0))
        if "loss/policy" in row and "loss/a3c" in out:
            a3c = sum(float(row.get(f"loss/{p}", 0.0)) for p in ("policy", "value", "entropy"))
            out["loss/a3c"][0].append(step)
            out["loss/a3c"][1].append(a3c)
        for k in keys:
            if k != "loss/a3c" and k in row:
                out[k][0].append(step)
                out[k][1].append(float(row[k]))
    return out


def smooth(values: Sequence[float], window: int) -> list[float]:
    """Trailing moving average over ``window`` points (1: unchanged)."""
    out, acc = [], 0.0
    for i, v in enumerate(values):
        acc += v
        if i >= window:
            acc -= values[i - window]
        out.append(acc / min(i + 1, window))
    return out


#: Runs with at most this many logged points get a marker on each (one point has no line to show).
_MARKERS_UP_TO = 15
_STYLES = ("-", "--", ":", "-.")  # after the 10 colours of the cycle: the same colours, another line style


def _figure(runs: Sequence[Path], panels: Sequence[tuple[str, str]], title: str, window: int) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = 3 if len(panels) > 2 else len(panels)
    rows = (len(panels) + cols - 1) // cols
    ncol = min(len(runs), 3 if cols >= 3 else 2) or 1
    legend_rows = -(-len(runs) // ncol)
    fig = Figure(figsize=(4.2 * cols, 3.2 * rows + 0.25 * legend_rows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    data = {r: curves(r, [k for k, _ in panels]) for r in runs}
    labels = {r: run_label(r) for r in runs}
    handles: dict[str, Any] = {}
    for ax, (key, label) in zip(axes.flat, panels, strict=False):
        for i, r in enumerate(runs):
            xs, ys = data[r][key]
            if not xs:
                continue
            ys = smooth(ys, window) if key.startswith(("train/", "loss/")) else ys
            few = len(xs) <= _MARKERS_UP_TO
            (line,) = ax.plot(xs, ys, color=f"C{i % 10}", linestyle=_STYLES[(i // 10) % len(_STYLES)],
                              marker="o" if few else None, markersize=4, label=labels[r])  # fmt: skip
            handles.setdefault(labels[r], line)
        if not ax.lines:  # say so instead of an empty frame with meaningless ticks
            ax.text(0.5, 0.5, "not logged by these runs", ha="center", va="center", transform=ax.transAxes,
                    color="0.45")  # fmt: skip
            ax.set_xticks([])
            ax.set_yticks([])
        if len(panels) > 1:
            ax.set_title(label)
        else:  # the figure's title already says it (Figure 7): the label goes on the axis, not above it again
            ax.set_ylabel(label)
        ax.set_xlabel("episodes")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    if handles:  # below the panels, never over a curve; one entry per run, all runs
        fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=ncol, fontsize="small")
    fig.suptitle(title)
    return fig


def _dynamic(run: Path) -> bool:
    try:
        return read_run_config(run)["configs"]["task"]["scene_type"] == "dynamic"
    except Exception:
        return True


def plot_figures(runs: Sequence[str | Path], out_dir: str | Path, *, window: int = 10) -> list[Path]:
    """Write fig5.png, fig6.png and fig7.png (atomically) for the given training runs; returns the paths."""
    run_dirs = [Path(r) for r in runs]
    out = Path(out_dir)
    written = []
    dynamic = [r for r in run_dirs if _dynamic(r)] or run_dirs
    specs = [
        ("fig5.png", dynamic, FIG5, "Figure 5: dynamic scenes (training)"),
        ("fig6.png", run_dirs, FIG6, "Figure 6: all experiments (training)"),
        ("fig7.png", run_dirs, FIG7, "Figure 7: accuracy (validation)"),
    ]
    for name, selection, panels, title in specs:
        fig = _figure(selection, panels, title, window)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        atomic_write_bytes(out / name, buf.getvalue())
        written.append(out / name)
    return written
