"""Checks on output paths, made before a job writes anything: one clear line instead of an OSError half-way.

``mkdir(parents=True)`` or ``open(..., "w")`` under a path component that is a file fails with FileExistsError or
NotADirectoryError, which the CLI can only report as an internal error, and often only after a run directory or
part of the output exists.
"""

from __future__ import annotations

from pathlib import Path

from colman.errors import ConfigError


def _file_above(path: Path) -> Path | None:
    """The first existing path at or above ``path`` if it is not a folder (None when it is, or nothing exists)."""
    for p in (path, *path.parents):
        if p.exists() or p.is_symlink():
            return None if p.is_dir() else p
    return None


def folder_target(path: Path, flag: str) -> Path:
    """A folder about to be created (or filled): refuse it when it, or the first existing path above it, is a file."""
    p = _file_above(Path(path))
    if p is not None:
        if p == Path(path):
            raise ConfigError(f"{flag} {path} is a file, not a folder; give a folder; nothing was written")
        raise ConfigError(f"{flag} {path} cannot be made: {p} is a file, not a folder; nothing was written")
    return path


def file_target(path: Path, flag: str, suffix: str | None = None) -> Path:
    """A file about to be written: not a folder, not under a file, and named with ``suffix`` when one is given."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{flag} {path} is a folder; give a file name")
    if suffix is not None and path.suffix.lower() != suffix:
        raise ConfigError(f"{flag} {path}: the file is written as {suffix[1:].upper()}; give a name ending in {suffix}")
    p = _file_above(path.parent)
    if p is not None:
        raise ConfigError(f"{flag} {path} cannot be written: {p} is a file, not a folder; nothing was written")
    return path
