"""A study folder for the study tests: its spec and config files, written under a test's tmp_path."""

from __future__ import annotations

from pathlib import Path


def write_study(parent: Path, name: str, files: dict[str, str]) -> Path:
    """``parent/name`` holding ``files`` ({file name: its text}, study.toml among them); returns the folder."""
    folder = parent / name
    folder.mkdir()
    for file, text in files.items():
        (folder / file).write_text(text)
    return folder
