"""The paper's Figures 5-7: metric curves over training episodes, read from the runs' ``metrics.jsonl``.

- Figure 5 (dynamic-scene runs; the static ones when no run is dynamic, and its title says which): (a) accuracy
  (b) episode length (c) final distance (d) MD-SPL (e) reward (f) A3C loss;
- Figure 6 (all runs): (a) accuracy (b) episode length (c) final distance (d) reward (e) MD-SPL;
- Figure 7: validation accuracy.

The training accuracy panels draw two curves per run: all episodes (solid; during the DAgger warm start the expert
plays part of them, so this curve falls as the expert withdraws) and the episodes the policy played alone, without
an expert step (dashed: the policy's own success; it starts when such episodes do).

Train curves use the ``train/*`` means the trainer logs every ``log_every`` episodes, smoothed with a trailing
moving average (``smooth`` points; TensorBoard-style smoothing is what the paper's curves show); validation
curves use ``val/*``. Runs are labelled with the paper's experiment names (CNN-D, CLIP-D-WT, ...).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from colman.config.settings import TrainSettings
from colman.tracking.atomic import atomic_write_bytes
from colman.tracking.emissions_report import default_run_name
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
#: A second curve drawn dashed in a key's panel, and the legend entries of the two: {key: (key, solid, dashed)}.
COMPANIONS = {"train/success": ("train/success_policy_alone", "all episodes", "policy alone")}


def run_label(run_dir: Path) -> str:
    try:
        cfg = read_run_config(run_dir)
        if "model" not in cfg.get("configs", {}):  # an eval run: its own name says what it scored
            return run_dir.name
        name = default_run_name(TrainSettings.from_recorded(cfg.get("configs", {})))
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
    keys = [k for k, _ in panels] + [COMPANIONS[k][0] for k, _ in panels if k in COMPANIONS]
    data = {r: curves(r, keys) for r in runs}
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
            if key in COMPANIONS:
                cx, cy = data[r][COMPANIONS[key][0]]
                if cx:
                    ax.plot(cx, smooth(cy, window), color=line.get_color(), linestyle="--",
                            marker="o" if len(cx) <= _MARKERS_UP_TO else None, markersize=3)  # fmt: skip
        if key in COMPANIONS and ax.lines:  # which line is whose: one entry per style, in the panel
            from matplotlib.lines import Line2D

            _, solid, dashed = COMPANIONS[key]
            styles = [Line2D([], [], color="0.3", linestyle=ls) for ls in ("-", "--")]
            ax.legend(styles, [solid, dashed], loc="best", fontsize="x-small", framealpha=0.6)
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


def _scene_type(run: Path) -> str | None:
    try:
        return str(read_run_config(run)["configs"]["task"]["scene_type"])
    except Exception:  # a run without a readable config: drawn with the dynamic ones, as before
        return None


def figure_specs(run_dirs: Sequence[Path]) -> list[tuple[str, list[Path], list[tuple[str, str]], str]]:
    """(file name, runs, panels, title) of Figures 5-7. Figure 5 is the paper's dynamic-scene figure: its runs are
    the dynamic ones, or every run when none is, and its title says which."""
    kinds = {r: _scene_type(r) for r in run_dirs}
    dynamic = [r for r in run_dirs if kinds[r] in ("dynamic", None)]
    if dynamic:
        fig5, what = dynamic, "dynamic scenes"
    else:
        fig5 = list(run_dirs)
        what = "static scenes" if all(k == "static" for k in kinds.values()) else "all runs"
    return [
        ("fig5.png", fig5, FIG5, f"Figure 5: {what} (training)"),
        ("fig6.png", list(run_dirs), FIG6, "Figure 6: all experiments (training)"),
        ("fig7.png", list(run_dirs), FIG7, "Figure 7: accuracy (validation)"),
    ]


#: SYNC's coordination over training, from its validation rounds (docs/study.md): the joint policy's distance from
#: the product of its marginals, its probability of a lone pickup, and the mixture weights.
COORDINATION = [("val/dist_to_low_rank", "distance to rank one (validation)"),
                ("val/invalid_prob_mass", "invalid probability mass (validation)"),
                ("val/mixture_max_weight", "largest mixture weight (validation)"),
                ("val/mixture_weight_sd", "mixture weight sd over steps (validation)")]  # fmt: skip


def plot_panels(runs: Sequence[str | Path], panels: Sequence[tuple[str, str]], title: str, path: str | Path) -> Path:
    """One figure of ``panels`` ((metrics key, axis label)) against training episodes for ``runs``, written
    atomically to ``path`` (as Figures 5-7 are drawn)."""
    fig = _figure([Path(r) for r in runs], panels, title, 10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


def plot_figures(runs: Sequence[str | Path], out_dir: str | Path, *, window: int = 10) -> list[Path]:
    """Write fig5.png, fig6.png and fig7.png (atomically) for the given training runs; returns the paths."""
    out = Path(out_dir)
    written = []
    for name, selection, panels, title in figure_specs([Path(r) for r in runs]):
        fig = _figure(selection, panels, title, window)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        atomic_write_bytes(out / name, buf.getvalue())
        written.append(out / name)
    return written
