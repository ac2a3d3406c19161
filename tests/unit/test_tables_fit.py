"""Tables fit the terminal: columns fold or split, names and numbers are never cut (colman.tablefit)."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from colman.evaluation.tables import cell, rich_table
from colman.tablefit import fit_tables, fold_ci
from colman.tasks.metrics import METRICS, OPTIONAL_METRICS, summarize


def render(renderable, width: int) -> list[str]:
    console = Console(file=io.StringIO(), width=width, color_system=None, legacy_windows=False)
    console.print(renderable)
    return console.file.getvalue().splitlines()


def _summary():
    records = []
    for i, difficulty in enumerate(["easy", "medium", "hard", "easy"]):
        r = {k: 100.0 + 17.123 * i for k, _, _ in METRICS + OPTIONAL_METRICS}
        r.update(difficulty=difficulty, reward=-8.57 - i)
        records.append(r)
    return summarize(records)


@pytest.mark.parametrize("width", [60, 80, 100, 200])
def test_the_eval_table_fits_and_keeps_every_number(width):
    summary = _summary()
    lines = render(rich_table(summary, "checkpoint run-x on val (5 scenes, dynamic, 10 episodes)", width), width)
    text = "\n".join(lines)
    assert max(len(x) for x in lines) <= width
    assert "…" not in text
    keys = [k for k in summary["all"] if k != "n"]
    for b in ("all", "easy", "medium", "hard"):
        for k in keys:
            if summary[b]["n"]:
                mean, _, ci = cell(summary[b], k).partition("±")  # a bin of one episode has no interval
                assert mean in text and (not ci or f"±{ci}" in text), (b, k)


def test_a_table_that_fits_is_left_alone():
    rows = [["a", "1.000±0.100"], ["b", "2.000±0.200"]]
    title, t = fit_tables("t", ["name", "value"], rows, 80)
    assert render(title, 80) == ["t"] and any("1.000±0.100" in line for line in render(t, 80))


def test_the_ci_folds_under_its_mean_before_columns_split():
    assert fold_ci([["a", "1±2", "-"]]) == [["a", "1\n±2", "-"]]
    assert fold_ci([["a", "b", "1 ± 2"]], keys=2, sep=" ± ") == [["a", "b", "1\n± 2"]]
    rows = [["a-long-name", *[f"{i}.123±0.456" for i in range(6)]]]
    headers = ["run", *[f"m{i}" for i in range(6)]]
    full = max(len(x) for x in render(fit_tables(None, headers, rows, 1000)[0], 1000))
    tables = fit_tables(None, headers, rows, full - 10, fold=fold_ci)
    lines = render(tables[0], full - 10)
    assert len(tables) == 1 and max(map(len, lines)) <= full - 10
    assert any(line.split("│")[2].strip() == "±0.456" for line in lines if line.count("│") > 2)


def test_split_tables_repeat_the_key_columns_and_show_every_cell():
    rows = [[f"run-{i}-with-a-long-name", *[f"{j * 1.5 + i:.3f}" for j in range(10)]] for i in range(3)]
    headers = ["Run", *[f"Metric {j}" for j in range(10)]]
    title, *tables = fit_tables("T", headers, rows, 60)
    assert len(tables) > 1 and render(title, 60) == ["T"]
    text = "\n".join(line for t in tables for line in render(t, 60))
    assert all(len(line) <= 60 for t in tables for line in render(t, 60))
    for r in rows:
        assert text.count(r[0]) == len(tables)  # the name on every part, whole
        assert all(c in text for c in r[1:])
    assert "(1/" in text and "…" not in text


def test_compare_and_emissions_tables_at_80_columns(tmp_path):
    from colman.evaluation.compare import compare_table

    rows = [{"run": "eval-CNN-D-SYNC-ep0100000-val-20261217-180409", "source": "eval val (1000 ep)",
             **{k: (0.123456, 0.0123) for k in ("md_spl", "ep_length", "final_distance", "success", "reward")}}]  # fmt: skip
    lines = render(compare_table(rows, 80), 80)
    text = "\n".join(lines)
    assert max(map(len, lines)) <= 80 and "…" not in text
    assert rows[0]["run"] in text and "0.1235" in text and "± 0.012" in text
