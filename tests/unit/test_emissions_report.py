"""colman emissions report: experiment names, sums worked out by hand, Table III's layout, formats that parse."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from colman.cli.app import main
from colman.config import A3CConfig, ModelConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.errors import ConfigError, DataError
from colman.tracking.emissions_report import (
    ICE_CAR_KG_CO2EQ_PER_KM,
    build_report,
    default_run_name,
    emissions_report,
    experiment_name,
    session_totals,
)
from colman.tracking.emissions_views import format_report

HEADER = ["timestamp", "project_name", "run_id", "duration", "emissions", "cpu_energy", "gpu_energy", "ram_energy",
          "energy_consumed", "country_iso_code"]  # fmt: skip

# The paper's Table III: (name, encoder, text, scene, hours, kg CO2eq, km in the paper)
PAPER = [
    ("cnn-s", "cnn", False, "static", 15, 1.62, 6.55),
    ("clip-s-wot", "clip", False, "static", 10, 1.08, 4.36),
    ("cnn-d", "cnn", False, "dynamic", 37, 4.0, 16.1),
    ("clip-d-wot", "clip", False, "dynamic", 43, 4.64, 18.7),
    ("clip-d-wt", "clip", True, "dynamic", 31, 3.35, 13.5),
]


def make_run(root: Path, name: str, *, kind: str = "train", configs: dict | None = None,
             rows: list[dict] | None = None, header: list[str] = HEADER) -> Path:  # fmt: skip
    d = root / name
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"kind": kind, "configs": configs or {}}))
    if rows is not None:
        with open(d / "emissions.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=header, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    return d


def train_configs(encoder: str = "cnn", text: bool = False, scene: str = "dynamic") -> dict:
    return {"model": {"encoder": encoder, "text": text, "head": "sync", "comm": True},
            "task": {"scene_type": scene}, "emissions": {"emissions": True}}  # fmt: skip


def row(run_id: str, hours: float, kg: float, cpu: float = 0.0, gpu: float = 0.0, ram: float = 0.0) -> dict:
    return {"run_id": run_id, "duration": hours * 3600, "emissions": kg, "cpu_energy": cpu, "gpu_energy": gpu,
            "ram_energy": ram, "energy_consumed": cpu + gpu + ram, "country_iso_code": "DEU"}  # fmt: skip


def paper_runs(root: Path) -> Path:
    for name, enc, text, scene, hours, kg, _ in PAPER:
        make_run(root, name, configs=train_configs(enc, text, scene), rows=[row("s1", hours, kg, gpu=kg / 0.38)])
    return root


@pytest.mark.parametrize(
    "encoder, text, scene, extra, expected",
    [
        ("cnn", False, "static", {}, "CNN-S"),
        ("cnn", False, "dynamic", {}, "CNN-D"),
        ("clip", False, "static", {}, "CLIP-S-WOT"),
        ("clip", False, "dynamic", {}, "CLIP-D-WOT"),
        ("clip", True, "dynamic", {}, "CLIP-D-WT"),
        ("cnn", False, "dynamic", {"head": "marginal"}, "CNN-D-marginal"),
        ("clip", True, "static", {"comm": False}, "CLIP-S-WT-nocomm"),
    ],
)
def test_experiment_names_are_the_papers(encoder, text, scene, extra, expected):
    configs = train_configs(encoder, text, scene)
    configs["model"].update(extra)
    assert experiment_name(configs) == expected


def test_agents_that_cannot_see_each_other_are_marked():
    configs = train_configs("cnn", False, "dynamic")
    configs["sim"] = {"visible_agents": False}
    assert experiment_name(configs) == "CNN-D-noimplicit"
    configs["sim"] = {"visible_agents": True}
    assert experiment_name(configs) == "CNN-D"


def test_experiment_name_without_sections():
    assert experiment_name({"model": {"encoder": "clip", "text": True}}) == "CLIP-WT"
    assert experiment_name({}) == ""


def test_a_training_run_is_named_after_its_experiment_and_the_toy_problem_after_itself():
    settings = TrainSettings(model=ModelConfig(encoder="clip", text=True), task=TaskConfig(scene_type="static"))
    assert default_run_name(settings) == "CLIP-S-WT"
    assert default_run_name(settings.replace(train=A3CConfig(problem="toy"))) == "toy"


def test_naming_a_run_and_labelling_it_in_a_plot_import_no_torch(tmp_path):
    run = tmp_path / "r1"
    run.mkdir()
    configs = {"model": {"encoder": "clip", "text": False}, "task": {"scene_type": "dynamic"}}
    (run / "config.json").write_text(json.dumps({"kind": "train", "configs": configs}))
    code = (
        "import sys; from pathlib import Path; import colman.tracking.emissions_report; "
        "print('torch' in sys.modules); from colman.evaluation.plots import run_label; "
        f"print(run_label(Path({str(run)!r}))); print('torch' in sys.modules); "
        "import colman.evaluation.command; print('torch' in sys.modules)"
    )  # fmt: skip  (eval --compare: no torch)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120,
                         env={**os.environ, "OMP_NUM_THREADS": "1"}).stdout  # fmt: skip
    assert out.splitlines() == ["False", "CLIP-D-WOT (r1)", "False", "False"]


def test_session_totals_by_hand():
    rows = [  # session a saved twice (rows are cumulative), then a resumed session b
        {k: str(v) for k, v in row("a", 0.5, 0.25, cpu=0.1, gpu=0.5, ram=0.05).items()},
        {k: str(v) for k, v in row("a", 1.0, 0.5, cpu=0.2, gpu=1.0, ram=0.1).items()},
        {k: str(v) for k, v in row("b", 2.0, 1.0, cpu=0.4, gpu=2.0, ram=0.2).items()},
    ]
    t, sessions = session_totals(rows)
    assert sessions == 2
    assert t.hours == pytest.approx(3.0) and t.kg_co2eq == pytest.approx(1.5)
    assert (t.cpu_kwh, t.gpu_kwh, t.ram_kwh, t.kwh) == pytest.approx((0.6, 3.0, 0.3, 3.9))


def test_car_factor_reproduces_the_papers_km():
    assert ICE_CAR_KG_CO2EQ_PER_KM == pytest.approx(0.2485, abs=1e-4)
    for *_, kg, km in PAPER:
        assert kg / ICE_CAR_KG_CO2EQ_PER_KM == pytest.approx(km, rel=0.01)


def test_table_iii_layout_and_totals(tmp_path):
    report = build_report([paper_runs(tmp_path)])
    groups = report.groups()
    assert [g for g, _, _ in groups] == ["static", "dynamic"]
    assert [r.experiment for _, runs, _ in groups for r in runs] == [
        "CNN-S", "CLIP-S-WOT", "CNN-D", "CLIP-D-WOT", "CLIP-D-WT"]  # fmt: skip
    assert groups[0][2].kg_co2eq == pytest.approx(1.62 + 1.08)
    assert groups[1][2].hours == pytest.approx(37 + 43 + 31)
    assert report.total.kg_co2eq == pytest.approx(sum(p[5] for p in PAPER))
    assert report.total.hours == pytest.approx(sum(p[4] for p in PAPER))
    assert report.total.kwh == pytest.approx(sum(r.totals.kwh for r in report.runs))


def test_formats_parse_and_agree(tmp_path):
    report = build_report([paper_runs(tmp_path)])
    data = json.loads(format_report(report, "json"))
    assert data["car_kg_co2eq_per_km"] == pytest.approx(ICE_CAR_KG_CO2EQ_PER_KM) and "EPA" in data["car_factor_source"]
    assert data["total"]["kg_co2eq"] == pytest.approx(sum(r["kg_co2eq"] for r in data["runs"]))
    assert data["total"]["car_km"] == pytest.approx(data["total"]["kg_co2eq"] / ICE_CAR_KG_CO2EQ_PER_KM)
    assert [g["title"] for g in data["groups"]] == ["Static scenes", "Dynamic scenes"]

    rows = list(csv.DictReader(format_report(report, "csv").splitlines()))
    assert [r["experiment"] for r in rows] == [r["experiment"] for r in data["runs"]]
    assert sum(float(r["kg_co2eq"]) for r in rows) == pytest.approx(data["total"]["kg_co2eq"])
    assert rows[2]["car_km"] and float(rows[2]["car_km"]) == pytest.approx(16.1, rel=0.01)

    md = format_report(report, "markdown")
    table = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len({ln.count("|") for ln in table}) == 1  # every row has the header's number of cells
    assert re.fullmatch(r"\|(:?-+:?\|)+", table[1])
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in table]
    assert cells[0][:3] == ["Run", "Experiment", "Hours"]
    assert ["**Static scenes**", "**Dynamic scenes**"] == [c[0] for c in cells if c[0].startswith("**S") or
                                                            c[0].startswith("**D")]  # fmt: skip
    total = next(c for c in cells if c[0] == "**Total**")
    assert total[2] == "136" and float(total[7]) == pytest.approx(14.7, abs=0.05)
    assert "EPA" in md

    text = format_report(report, "table")
    for name, *_ in PAPER:
        assert name in text
    assert "Static scenes" in text and "Dynamic scenes" in text and "Total" in text


def test_runs_without_emissions_say_why_and_the_rest_is_reported(tmp_path):
    make_run(tmp_path, "good", configs=train_configs(), rows=[row("s", 1, 0.5, gpu=1.0)])
    make_run(tmp_path, "off", configs={**train_configs(), "emissions": {"emissions": False}})
    make_run(tmp_path, "collect-1", kind="collect", configs={"sim": {}})
    make_run(tmp_path, "empty", configs=train_configs(), rows=[])
    make_run(tmp_path, "foreign", configs=train_configs(), rows=[{"a": 1}], header=["a", "b"])
    make_run(tmp_path, "garbled", configs=train_configs(), rows=[{**row("s", 1, 0.5), "emissions": "lots"}])
    make_run(tmp_path, "lost", configs=train_configs())
    (tmp_path / "not-a-run").mkdir()
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{")
    report = build_report([tmp_path])
    assert [r.name for r in report.runs] == ["good"]
    why = {s.path.name: s.reason for s in report.skipped}
    assert "tracking was off" in why["off"]
    assert "no [emissions] section" in why["collect-1"]
    assert "no rows" in why["empty"]
    assert "lacks column(s) duration" in why["foreign"]
    assert "'lots', not a number" in why["garbled"]
    assert "although tracking was on" in why["lost"]
    assert "no config.json" in why["not-a-run"]
    assert "not valid JSON" in why["broken"]
    assert len(report.notes()) == 8


def test_other_kinds_are_reported_with_their_kind(tmp_path):
    make_run(tmp_path, "c", kind="collect", configs={"emissions": {}}, rows=[row("s", 2, 0.1)])
    make_run(tmp_path, "e", kind="eval", configs=train_configs("clip", True), rows=[row("s", 1, 0.2)])
    make_run(tmp_path, "t", configs=train_configs(scene="static"), rows=[row("s", 3, 0.3)])
    groups = build_report([tmp_path]).groups()
    assert [(g, [r.experiment for r in runs]) for g, runs, _ in groups] == [
        ("static", ["CNN-S"]), ("collect", ["collect"]), ("eval", ["eval"])]  # fmt: skip


def test_bad_calls_are_errors_and_write_nothing(tmp_path):
    out, plot = tmp_path / "report.md", tmp_path / "chart.png"
    out.write_text("old report")
    plot.write_bytes(b"old chart")
    make_run(tmp_path / "runs", "off", configs={"emissions": {"emissions": False}})
    with pytest.raises(DataError, match="no emissions data in .*off: tracking was off"):
        emissions_report([tmp_path / "runs"], fmt="markdown", output=out, plot=plot)
    with pytest.raises(DataError, match="does not exist"):
        emissions_report([tmp_path / "nope"], output=out)
    with pytest.raises(ConfigError, match="--format 'xml' is not one of table, csv, markdown, json"):
        emissions_report([tmp_path / "runs"], fmt="xml", output=out)
    with pytest.raises(ConfigError, match="must end in .png"):
        emissions_report([tmp_path / "runs"], plot=tmp_path / "chart.gif")
    with pytest.raises(ConfigError, match="above 0"):
        emissions_report([tmp_path / "runs"], car_kg_per_km=0)
    assert out.read_text() == "old report" and plot.read_bytes() == b"old chart"


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["emissions", "report", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err


def test_cli_writes_output_and_plot(tmp_path, capsys):
    from PIL import Image

    paper_runs(tmp_path / "runs")
    out, plot = tmp_path / "t3.md", tmp_path / "t3.png"
    code = main(["emissions", "report", str(tmp_path / "runs"), "-f", "markdown", "-o", str(out), "--plot", str(plot)])
    assert code == 0
    assert out.read_text().startswith("| Run | Experiment |")
    with Image.open(plot) as im:
        assert im.format == "PNG" and im.width > 600 and im.height > 400
        assert len(im.convert("RGB").getcolors(maxcolors=1 << 20)) > 8  # bars, not an empty canvas
    assert "wrote" in capsys.readouterr().err


def test_custom_car_factor(tmp_path, capsys):
    make_run(tmp_path, "r", configs=train_configs(), rows=[row("s", 1, 2.0)])
    assert main(["emissions", "report", str(tmp_path), "-f", "json", "--car-kg-per-km", "0.2"]) == 0
    assert json.loads(capsys.readouterr().out)["total"]["car_km"] == pytest.approx(10.0)


@pytest.mark.parametrize("target", ["runs/cnn-d/emissions.csv", "runs/cnn-d/config.json", "runs/cnn-d/tb/x.json"])
@pytest.mark.parametrize("flag", ["-o", "--plot"])
def test_report_never_overwrites_a_file_of_a_run(tmp_path, capsys, monkeypatch, target, flag):
    """`-o runs/x/emissions.csv` used to replace the run's measurements with the report, silently."""
    monkeypatch.chdir(tmp_path)
    paper_runs(tmp_path / "runs")
    path = tmp_path / target
    if flag == "--plot":
        path = path.with_suffix(".png")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"precious")
    assert main(["emissions", "report", "runs", "-f", "csv", flag, str(path.relative_to(tmp_path))]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "run" in err[0], err
    assert path.read_bytes() == b"precious"


@pytest.mark.parametrize("flag", ["-o", "--plot"])
def test_report_target_that_is_a_folder_or_under_a_file(tmp_path, capsys, monkeypatch, flag):
    monkeypatch.chdir(tmp_path)
    paper_runs(tmp_path / "runs")
    (tmp_path / "folder.png").mkdir()
    (tmp_path / "afile").write_text("keep")
    for target, needle in (("folder.png", "is a folder"), ("afile/t.png", "is a file")):
        assert main(["emissions", "report", "runs", flag, target]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "folder.png", "runs"]
    assert list((tmp_path / "folder.png").iterdir()) == []


def test_report_output_and_plot_must_differ(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    paper_runs(tmp_path / "runs")
    assert main(["emissions", "report", "runs", "-o", "t.png", "--plot", "t.png"]) == 2
    assert "same file" in capsys.readouterr().err
    assert not (tmp_path / "t.png").exists()


def test_report_may_write_new_files_next_to_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    paper_runs(tmp_path / "runs")
    assert main(["emissions", "report", "runs", "-f", "markdown", "-o", "runs/table3.md"]) == 0
    assert main(["emissions", "report", "runs", "-f", "markdown", "-o", "runs/table3.md"]) == 0  # a report again
    assert (tmp_path / "runs" / "table3.md").read_text().startswith("| Run |")


def test_distributed_runs_are_flagged_as_one_node_only(tmp_path, capsys):
    """Only rank 0 tracks a `train --distributed` run (docs/distributed.md), so over several nodes its figures are
    one node's: the report says so (stderr note, JSON field, a footnote under the Markdown table)."""
    cfg = train_configs()
    cfg["train"] = {"distributed": True}
    make_run(tmp_path, "dp", configs=cfg, rows=[row("s", 2, 1.0)])
    make_run(tmp_path, "hogwild", configs=train_configs(), rows=[row("s", 1, 0.5)])
    assert main(["emissions", "report", str(tmp_path), "-f", "json"]) == 0
    out, err = capsys.readouterr()
    runs = {r["run"]: r for r in json.loads(out)["runs"]}
    assert runs["dp"]["distributed"] is True and runs["hogwild"]["distributed"] is False
    assert "dp" in err and "rank 0" in err and "hogwild" not in err
    assert main(["emissions", "report", str(tmp_path), "-f", "markdown"]) == 0
    md = capsys.readouterr().out
    (foot,) = [ln for ln in md.splitlines() if "rank 0" in ln]
    assert "dp" in foot and "hogwild" not in foot


def test_plot_of_runs_without_energy_warns_nothing(tmp_path):
    """A run whose meters read 0 kWh: the energy chart has no bars, and matplotlib must not warn on stderr."""
    import warnings

    from colman.tracking.emissions_views import plot_report

    make_run(tmp_path, "r", kind="eval", configs={"emissions": {"emissions": True}}, rows=[row("s", 0, 0.0)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_report(build_report([tmp_path]), tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 0


def test_truncated_row_is_damaged_not_zero(tmp_path, capsys):
    """A row cut short (a writer killed mid-line, not colman's atomic one) must not count its missing kWh as 0."""
    d = make_run(tmp_path, "cut", configs=train_configs(), rows=[row("s1", 1, 0.5, cpu=1.0)])
    text = (d / "emissions.csv").read_text()
    (d / "emissions.csv").write_text(text + "x,s2,7200,0.9\n")  # header order: timestamp, project, run_id, duration...
    make_run(tmp_path, "ok", configs=train_configs(), rows=[row("s1", 1, 0.5, cpu=1.0)])
    assert main(["emissions", "report", str(tmp_path), "-f", "json"]) == 0
    out, err = capsys.readouterr()
    assert [r["run"] for r in json.loads(out)["runs"]] == ["ok"]
    assert "cut" in err and "truncated" in err


@pytest.mark.parametrize("width", [80, 120])
def test_the_table_fits_the_width_and_cuts_no_name_or_number(tmp_path, width):
    root = paper_runs(tmp_path)
    long = "eval-CNN-D-SYNC-ep0100000-val-20261217-180409"
    make_run(root, long, kind="eval", configs={"emissions": {}}, rows=[row("s", 0.01, 0.0000516, cpu=1e-4, ram=2e-5)])
    text = format_report(build_report([root]), "table", width=width)
    lines = text.splitlines()
    assert max(len(x) for x in lines if "│" in x or "┃" in x) <= width
    assert "…" not in text and long in text and "5.16e-05" in text and "1.00e-04" in text
    assert "GPU kWh" in text and "GPU kWh: 0" not in text
    only = tmp_path / "only"
    make_run(only, long, kind="eval", configs={"emissions": {}}, rows=[row("s", 0.01, 0.0000516, cpu=1e-4, ram=2e-5)])
    text = format_report(build_report([only]), "table", width=width)
    assert "GPU kWh: 0 for every run" in text and "GPU kWh ┃" not in text  # an all-zero column is dropped, and said
