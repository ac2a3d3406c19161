"""One writer per folder: a lock file that names the process holding it.

``colman collect`` locks its dataset folder (``.collect.lock``) and every run directory is locked by the job that
writes it (``.run.lock``: train, new or resumed, finetune-clip, eval), so that two processes never write the same
checkpoints, shards or metric log. The lock is an ``flock`` on the file (the kernel drops it when its holder dies,
``kill -9`` included, so a killed job never blocks the next one) and the file holds the holder's pid, host,
process start time and command, so that a refused second writer is told which process holds the folder.

Where ``flock`` is not honoured (some network filesystems), the recorded holder still decides: a lock whose
process is alive on this host with the same start time is held; one whose pid is gone, or was reused by another
process (another start time), is stale and taken over.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import json
import os
import socket
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

from colman.errors import ColmanError


class LockHeldError(ColmanError):
    """Another live process writes this folder."""


@dataclass(frozen=True)
class Holder:
    """Who holds a lock: enough to tell a live holder from a dead one whose pid was reused."""

    pid: int
    host: str
    started: str | None  # the process start time in clock ticks since boot (/proc/PID/stat), None off Linux
    since: str  # wall-clock time the lock was taken (for the message)
    command: str

    def describe(self) -> str:
        return f"pid {self.pid} on {self.host}, since {self.since}: {self.command}"


def _stat(pid: int) -> list[str]:
    """The fields of /proc/PID/stat from the state on (field 3); [] when there is no such process."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as fh:
            stat = fh.read()
    except OSError:
        return []
    # the command name (field 2) may hold spaces and parentheses: the fields after the last ')' are fixed
    return stat.rsplit(")", 1)[-1].split()


def process_start(pid: int) -> str | None:
    """The start time of process ``pid`` (clock ticks since boot), or None when there is no such process."""
    fields = _stat(pid)
    return fields[19] if len(fields) > 19 else None


def is_alive(holder: Holder) -> bool:
    """Whether the recorded holder is still running (another host's process cannot be checked: assume it is)."""
    if holder.host != socket.gethostname():
        return True
    if not Path("/proc/self/stat").exists():  # no /proc: only whether the pid exists
        try:
            os.kill(holder.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    fields = _stat(holder.pid)
    # a zombie (dead, not yet reaped: a killed job's orphan where nothing reaps them) holds nothing any more
    return holder.started is not None and len(fields) > 19 and fields[19] == holder.started and fields[0] not in "ZX"


def _me() -> Holder:
    argv = [Path(sys.argv[0]).name if sys.argv else "python", *sys.argv[1:]]
    return Holder(
        pid=os.getpid(),
        host=socket.gethostname(),
        started=process_start(os.getpid()),
        since=_dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        command=" ".join(argv)[:200],
    )


def _read(fh: IO[str]) -> Holder | None:
    fh.seek(0)
    try:
        d = json.loads(fh.read() or "null")
        return Holder(**d) if isinstance(d, dict) else None
    except (ValueError, TypeError):
        return None  # empty (released), or written by a colman without holder records


def _refuse(subject: str, holder: Holder | None, fix: str) -> LockHeldError:
    who = f" ({holder.describe()})" if holder is not None else ""
    return LockHeldError(f"{subject}{who}; {fix}")


@contextlib.contextmanager
def hold(path: str | os.PathLike[str], *, subject: str, fix: str) -> Iterator[Holder]:
    """Hold the lock file ``path`` for the block, or raise :class:`LockHeldError` ``"<subject> (<holder>); <fix>"``.

    ``subject`` says what is busy ("run runs/x is being written by another colman process"), ``fix`` what to do.
    The file is left behind, empty, when the block ends (an empty or stale file never blocks anyone).
    """
    p = Path(path)
    fh: Any = open(p, "a+", encoding="utf-8")  # noqa: SIM115 - held open for the block
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise _refuse(subject, _read(fh), fix) from None
        other = _read(fh)
        if other is not None and other.pid != os.getpid() and is_alive(other):
            raise _refuse(subject, other, fix)  # flock not honoured here, but its holder still runs
        me = _me()
        with contextlib.suppress(OSError):  # a full disk: the flock still holds, only the holder's name is missing
            fh.seek(0)
            fh.truncate()
            fh.write(json.dumps(asdict(me)) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        try:
            yield me
        finally:
            with contextlib.suppress(OSError):
                fh.seek(0)
                fh.truncate()
                fh.flush()
    finally:
        fh.close()  # closing drops the flock


def live_holder(path: str | os.PathLike[str]) -> Holder | None:
    """The live process holding the lock file ``path`` (as its record says), None when nobody holds it."""
    try:
        with open(path, encoding="utf-8") as fh:
            holder = _read(fh)
    except OSError:
        return None
    return holder if holder is not None and is_alive(holder) else None


RUN_LOCK = ".run.lock"


def run_lock(run_dir: Path, kind: str) -> contextlib.AbstractContextManager[Holder]:
    """The lock of a run directory: one job writes a run at a time (a second ``--resume`` is refused)."""
    return hold(
        run_dir / RUN_LOCK,
        subject=f"run {run_dir} is being written by another colman process",
        fix=f"wait for it to finish or stop it, then run colman {kind} again",
    )
