"""--help of the config commands: common options first, choices and defaults as values, AI2-THOR's own panel,
flags without a value label, names never cut, and short enough to read at 80 columns."""

from __future__ import annotations

import dataclasses
import re

import pytest

from colman.cli.app import main
from colman.config import SimConfig


def _help(command: str, capsys, monkeypatch, width: int = 80) -> str:
    monkeypatch.setenv("COLUMNS", str(width))
    capsys.readouterr()
    assert main([command, "--help"]) == 0
    return capsys.readouterr().out


def _panel(out: str, title: str) -> str:
    m = re.search(rf"^{re.escape(title)}\n(.*?)(?:\n\n|\Z)", out, flags=re.S | re.M)
    assert m, title
    return m.group(1)


def test_train_help_fits_80_columns_and_cuts_no_name(capsys, monkeypatch):
    out = _help("train", capsys, monkeypatch)
    lines = out.splitlines()
    assert max(len(x.rstrip()) for x in lines) <= 80
    assert len(lines) < 250  # typer's layout took 346 lines
    assert "…" not in out and "(none)" not in out and "<bool>" not in out
    for f in dataclasses.fields(SimConfig):
        assert re.search(rf"--(\[no-\])?{f.name.replace('_', '-')}\b", out), f.name
    assert "--[no-]visible-agents" in out


def test_common_options_come_first_and_thor_has_its_own_panel(capsys, monkeypatch):
    out = _help("train", capsys, monkeypatch)
    headings = [x for x in out.splitlines() if x and not x.startswith(" ")]
    assert headings[0] == "Common options" and headings[-1] == "Options"
    common = _panel(out, "Common options")
    for flag in ("--scenes", "--scene-type", "--encoder", "--head", "--episodes", "--workers", "--resume", "--config"):
        assert flag in common
    thor = _panel(out, "AI2-THOR (--backend ai2thor)")
    assert sorted(re.findall(r"--thor-[a-z-]+", thor)) == sorted(
        "--" + f.name.replace("_", "-") for f in dataclasses.fields(SimConfig) if f.name.startswith("thor_")
    )
    assert "--thor-" not in _panel(out, "Simulator")


@pytest.mark.parametrize(
    ("command", "shown"),
    [("train", ["--head marginal|sync|central", "--encoder cnn|clip", "--scene-type static|dynamic",
                "--backend embedded|ai2thor", "--action-set code|paper", "[default: sync]", "[default: 100000]"]),
     ("eval", ["--agent expert|random|checkpoint|MODULE:FACTORY", "--split val|test", "[default: expert]", "[default: val]"])],
)  # fmt: skip
def test_choices_and_defaults_show_as_values(command, shown, capsys, monkeypatch):
    out = " ".join(_help(command, capsys, monkeypatch, width=200).split())
    for text in shown:
        assert text in out, text
