"""Atomic file writes: every artifact colman writes goes through here.

The data goes to a temporary file in the same directory, is flushed and fsync'ed, then renamed over the
target with ``os.replace`` (atomic on POSIX), and the directory is fsync'ed so the rename itself survives a
crash. A writer killed at any moment leaves either the old file or the new one, never a partial file.
A full filesystem (ENOSPC, or EDQUOT over a quota) removes the temporary file and raises
:class:`~colman.errors.DiskFullError` naming the folder and the bytes the write needed (:func:`disk_full`).
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from colman.errors import DiskFullError

#: The errnos of a write that found no room: the filesystem is full, or the user's quota is.
NO_SPACE = frozenset({errno.ENOSPC, errno.EDQUOT})


def _size(n: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


def disk_full(path: str | os.PathLike[str] | None, needed: int | None, *, more_than: bool = False) -> DiskFullError:
    """The one-line error for a write of ``needed`` bytes (None: unknown; ``more_than``: at least that many) to
    ``path`` (None: a file nobody named) that found its disk full."""
    if path is None:
        return DiskFullError(
            "no space left on a disk this job writes to (the file was not named); free some space, check "
            "`df` for the job's folders (--runs-dir, --out) and run again"
        )
    folder = Path(path).parent
    try:
        free = f"{_size(shutil.disk_usage(folder).free)} free"
    except OSError:
        free = "free space unknown"
    need = "did not fit" if needed is None else f"needed {'more than ' if more_than else ''}{_size(needed)}"
    return DiskFullError(
        f"no space left in {folder} ({free}): writing {Path(path).name} {need}; the previous version of the file "
        f"is kept and nothing partial was left; free some space there (or use another folder) and run again"
    )


def _umask() -> int:
    """The process umask, read without changing it where Linux allows (os.umask(0) would race other threads)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "wb", *, size: int | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file that replaces ``path`` atomically when the block exits without error.

    ``size``: the bytes that will be written, when known (for the message of a full disk; otherwise it says how
    many were written when the disk filled).
    """
    if mode not in ("w", "wb"):
        raise ValueError("atomic_open supports only 'w' and 'wb'")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as e:
        if e.errno in NO_SPACE:
            raise disk_full(target, size) from None
        raise
    try:
        # mkstemp creates the file 0600; give it the permissions a plain open() would (0666 minus the umask).
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
        _fsync_dir(target.parent)
    except BaseException as e:
        written = None
        with contextlib.suppress(OSError):
            written = os.stat(tmp).st_size  # how far a writer of unknown size got: it needed more
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.errno in NO_SPACE:
            if size is not None:
                raise disk_full(target, size) from None
            raise disk_full(target, written, more_than=True) from None
        raise


def is_stale_temp(path: Path) -> bool:
    """Whether ``path`` is a temporary file left by a writer killed inside :func:`atomic_open`."""
    return path.name.startswith(".") and path.name.endswith(".tmp") and path.is_file()


def remove_stale_temps(root: str | os.PathLike[str]) -> list[Path]:
    """Delete the temporary files killed writers left under ``root`` (call only when no writer is live,
    e.g. when a run is resumed); returns what was removed. The targets themselves were never touched."""
    removed = []
    for p in Path(root).rglob(".*.tmp"):
        if is_stale_temp(p):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                removed.append(p)
    return removed


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_open(path, "wb", size=len(data)) as fh:
        fh.write(data)


def append_row(fh: Any, path: str | os.PathLike[str], data: bytes) -> None:
    """Append ``data`` (one row of a log) to ``fh``, an unbuffered binary file open for appending on ``path``.

    A full disk cuts the file back to where the row began (no torn row) and raises :class:`DiskFullError`.
    """
    start = fh.seek(0, os.SEEK_END)
    try:
        view = memoryview(data)
        while view:
            view = view[fh.write(view) :]
    except OSError as e:
        if e.errno not in NO_SPACE:
            raise
        with contextlib.suppress(OSError):
            fh.truncate(start)
        raise disk_full(path, len(data)) from None


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Strict JSON: a NaN or infinite number (an empty bin's mean, a diverged loss) is written as ``null``, which
    every JSON reader accepts (Python's default ``NaN`` token is rejected by jq, JavaScript and most others)."""
    text = json.dumps(_finite(obj), indent=2, sort_keys=False, default=_json_default, allow_nan=False)
    atomic_write_text(path, text + "\n")


def _finite(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    if hasattr(o, "tolist") and not isinstance(o, str):  # numpy / torch values: their floats may be NaN too
        return _finite(o.tolist())
    return o


def atomic_torch_save(obj: Any, path: str | os.PathLike[str]) -> None:
    """``torch.save`` through a temporary file (the checkpoint is never half-written)."""
    import torch  # start-up time: torch loads only to write or read a checkpoint

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def _json_default(o: Any) -> Any:
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "item"):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")
