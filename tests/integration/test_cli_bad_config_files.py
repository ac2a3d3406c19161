"""Bad ``--config`` files and bad paths on the command line: one ``error:`` line, exit 2, nothing written.

Every command, with wrong inputs: a JSON list, a binary file, a folder given to --config; a NaN number; a file
where a folder is needed (these used to end in ``internal error: ...``, exit 1).
"""

from __future__ import annotations

import json

import pytest

from colman.cli.app import main


def _files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "internal error" not in err
    return lines[0]


@pytest.mark.parametrize(
    "name, content",
    [("list.json", b"[1, 2]"), ("scalar.json", b"3"), ("binary.toml", b"\xff\xfe\x00\x80"), ("nan.json", b"")],
)
@pytest.mark.parametrize("command", [["hpc-pack"], ["eval"], ["train"]])
def test_bad_config_file_is_one_line_exit_2(tmp_path, monkeypatch, capsys, name, content, command):
    monkeypatch.chdir(tmp_path)
    if name == "nan.json":
        section = {"hpc-pack": "hpc"}.get(command[0], "sim")
        key = "gpus" if section == "hpc" else "fov"
        content = json.dumps({section: {key: float("nan")}}).encode()  # json writes NaN
    (tmp_path / name).write_bytes(content)
    before = _files(tmp_path)
    assert main([*command, "--config", name]) == 2
    _one_error_line(capsys)
    assert _files(tmp_path) == before


def test_config_given_a_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "conf").mkdir()
    assert main(["hpc-pack", "--config", "conf"]) == 2
    assert "is a folder" in _one_error_line(capsys)


def test_nan_on_the_command_line_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["eval", "--pue", "nan", "--runs-dir", "runs"]) == 2
    assert "NaN" in _one_error_line(capsys)
    assert not (tmp_path / "runs").exists()
