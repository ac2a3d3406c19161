"""``--runs-dir`` that is a file (or lies under one): one ``error:`` line and exit 2 for every job command.

It used to end in ``internal error: NotADirectoryError`` (exit 1) when the run directory was created.
"""

from __future__ import annotations

import pytest

from colman.cli.app import main
from colman.config.run import RunConfig
from colman.errors import ConfigError


@pytest.mark.parametrize("runs_dir", ["afile", "afile/deeper"])
@pytest.mark.parametrize("command", [["eval", "--agent", "random"], ["train"], ["collect"]])
def test_runs_dir_under_a_file(tmp_path, monkeypatch, capsys, runs_dir, command):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("keep")
    assert main([*command, "--runs-dir", runs_dir, "--no-emissions"]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--runs-dir" in lines[0], err
    assert "is a file" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"] and (tmp_path / "afile").read_text() == "keep"


def test_runs_dir_that_is_a_folder_or_new_is_fine(tmp_path):
    assert RunConfig(runs_dir=str(tmp_path)).runs_dir == str(tmp_path)
    assert RunConfig(runs_dir=str(tmp_path / "new" / "runs")).runs_dir.endswith("runs")
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="run.runs_dir"):
        RunConfig(runs_dir=str(tmp_path / "f"))
