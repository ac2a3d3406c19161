"""The plots a reader must be able to read, at one run and at many: no overlapping labels, no legend over the
data, a marker where a run logged one point, a note where a panel has no data (emissions chart, Figures 5-7)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from colman.evaluation.plots import FIG6, FIG7, _figure
from colman.tracking.emissions_report import build_report
from colman.tracking.emissions_views import emissions_figure


def _emission_runs(root: Path, n: int) -> Path:
    header = "timestamp,project_name,run_id,duration,emissions,cpu_energy,gpu_energy,ram_energy,energy_consumed"
    for i in range(n):
        d = root / f"eval-CNN-D-SYNC-ep{i:07d}-val-20261217-180409"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"kind": "eval", "configs": {"emissions": {"emissions": True}}}))
        row = f"t,p,s{i},{36 * (i + 1)},{1e-4 * (i + 1)},{1e-4},{0},{2e-5},{1.2e-4}"
        (d / "emissions.csv").write_text(f"{header}\n{row}\n")
    return root


def _boxes(fig, texts):
    renderer = fig.canvas.get_renderer()
    return [t.get_window_extent(renderer) for t in texts if t.get_text()]


@pytest.mark.parametrize("n", [1, 3, 25])
def test_emissions_chart_labels_and_legend_never_overlap(tmp_path, n):
    report = build_report([_emission_runs(tmp_path, n)])
    if not report.runs:
        pytest.skip("the CSV columns of this CodeCarbon version differ")
    fig = emissions_figure(report)
    fig.canvas.draw()
    ax_e, ax_c = fig.axes[:2]
    labels = _boxes(fig, ax_e.get_yticklabels())
    assert len(labels) == n  # one label per run, every run
    assert all(not a.overlaps(b) for i, a in enumerate(labels) for b in labels[i + 1 :])
    (legend,) = fig.legends
    box = legend.get_window_extent(fig.canvas.get_renderer())
    for ax in (ax_e, ax_c):
        assert not box.overlaps(ax.get_window_extent()), "the legend covers a panel"
    assert fig.get_figheight() >= 0.3 * n  # the chart grows with the runs instead of squeezing them
    values = [t.get_text() for t in ax_c.texts]
    assert "1.00e-04" in values  # each bar carries its figure, however small next to the others


@pytest.mark.parametrize("n", [1, 25])
def test_the_car_distance_axis_has_readable_ticks(tmp_path, n):
    """Grams of CO2 are millimetres of driving: the car axis picks a unit whose ticks are short, apart and few (and
    the energy and CO2 axes write their small numbers in powers of ten)."""
    report = build_report([_emission_runs(tmp_path, n)])
    if not report.runs:
        pytest.skip("the CSV columns of this CodeCarbon version differ")
    fig = emissions_figure(report)
    fig.canvas.draw()
    (car,) = fig.axes[1].child_axes
    for axis in (car, *fig.axes[:2]):  # (the kWh and kg axes too)
        texts = [t for t in axis.get_xticklabels() if t.get_text()]
        boxes = _boxes(fig, texts)
        assert 2 <= len(boxes) <= 6 and all(len(t.get_text()) <= 5 for t in texts), [t.get_text() for t in texts]
        assert all(a.x1 + 4 < b.x0 for a, b in zip(boxes, boxes[1:], strict=False)), "tick labels run together"
    assert car.get_xlabel() in {f"{u} of an average ICE car" for u in ("km", "metres", "millimetres")}


def _train_run(root: Path, name: str, points: int, val: bool = False) -> Path:
    d = root / name
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"kind": "train", "configs": {}}))
    rows = []
    for k in range(points):
        rows.append({"step": 1000 * (k + 1), "train/success": 1 - math.exp(-k / 5), "train/ep_length": 500 - k,
                     "train/final_distance": 3.0, "train/reward": -8.0 + k, "train/md_spl": 0.1 * k})  # fmt: skip
        if val:
            rows.append({"step": 1000 * (k + 1), "val/success": 0.5})
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return d


def test_a_run_with_one_point_shows_a_marker_and_an_empty_panel_says_so(tmp_path):
    one = _train_run(tmp_path, "one", 1)
    fig = _figure([one], FIG6, "Figure 6", 10)
    for ax in fig.axes[: len(FIG6)]:
        (line,) = ax.lines
        assert line.get_marker() == "o" and len(line.get_xdata()) == 1
    fig7 = _figure([one], FIG7, "Figure 7", 10)
    assert [t.get_text() for t in fig7.axes[0].texts] == ["not logged by these runs"]


def test_a_one_panel_figure_names_its_axis_instead_of_repeating_its_title(tmp_path):
    fig = _figure([_train_run(tmp_path, "v", 5, val=True)], FIG7, "Figure 7: accuracy (validation)", 10)
    ax = fig.axes[0]
    assert ax.get_title() == "" and ax.get_ylabel() == FIG7[0][1]
    assert fig.get_suptitle() == "Figure 7: accuracy (validation)"
    many = _figure([_train_run(tmp_path, "w", 5)], FIG6, "Figure 6", 10)
    assert [a.get_title() for a in many.axes[: len(FIG6)]] == [label for _, label in FIG6]


def test_many_runs_get_distinct_styles_and_one_legend_below_the_panels(tmp_path):
    runs = [_train_run(tmp_path, f"r{i:02d}", 40, val=True) for i in range(14)]
    fig = _figure(runs, FIG6, "Figure 6", 10)
    fig.canvas.draw()
    lines = fig.axes[0].lines
    assert len({(ln.get_color(), ln.get_linestyle()) for ln in lines}) == 14
    assert all(ln.get_marker() in (None, "None", "") for ln in lines)  # long curves: no markers
    (legend,) = fig.legends
    assert len(legend.get_texts()) == 14
    box = legend.get_window_extent(fig.canvas.get_renderer())
    assert all(not box.overlaps(ax.get_window_extent()) for ax in fig.axes if ax.lines)
