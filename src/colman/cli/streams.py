"""Standard output and error that outlive their reader.

When the program reading colman's output exits (``colman train ... | head``, a ``tee`` that was killed, a closed
SSH session's pipe), every later write raises ``BrokenPipeError``. click then exits with status 1 without a word
and rich's console does the same from inside a progress bar refresh, so a fine-tuning or training job died
wherever it next printed, before its checkpoints were written. colman's jobs write their results to files, so
it is the terminal output that should give way: :func:`guard` wraps ``sys.stdout`` and ``sys.stderr`` so that
a broken pipe silences that stream (its file descriptor is pointed at ``/dev/null``, so nothing later fails
on it either, the interpreter's final flush included) and the job runs to its end. :func:`closed_note` then
says so on whichever stream still works.
"""

from __future__ import annotations

import os
import sys
from typing import Any, TextIO


class _Guarded:
    """A text stream that turns a broken pipe into silence (all other attributes are the wrapped stream's)."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.broken = False

    def _silence(self) -> None:
        self.broken = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())  # later writes, and flushes of what is buffered, succeed
            os.close(devnull)
        except (OSError, ValueError, AttributeError):  # no real file descriptor (a test's StringIO): just drop
            pass

    def write(self, text: str) -> int:
        if self.broken:
            return len(text)
        try:
            return self._stream.write(text)
        except BrokenPipeError:  # EPIPE (and ESHUTDOWN): the reader has gone
            self._silence()
            return len(text)

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        if self.broken:
            try:
                self._stream.flush()  # what was buffered goes to /dev/null
            except OSError:
                pass
            return
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._silence()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def guard() -> None:
    """Wrap sys.stdout and sys.stderr (once) so that a reader that went away does not stop the job."""
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is not None and not isinstance(stream, _Guarded):
            setattr(sys, name, _Guarded(stream))


def closed_note(finished: bool) -> str | None:
    """One line saying that standard output was dropped, written to stderr when it still works; None if it did not
    break. ``finished``: the job ended normally (its files are complete)."""
    out, err = sys.stdout, sys.stderr
    if not (isinstance(out, _Guarded) and out.broken):
        return None
    line = (
        "note: standard output was closed while colman ran (the program reading it exited); the rest of it was dropped"
    )
    if finished:
        line += ", and the job went on to its end: its files are complete"
    if isinstance(err, _Guarded) and not err.broken:
        err.write(line + "\n")
        err.flush()
    return line
