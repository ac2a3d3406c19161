"""ai2thor's FIFO server with a read that notices a dead Unity process at once, and how to say what happened.

Why (ai2thor 5.0.0, ``fifo_server.py`` ``_read_with_timeout``): with a read timeout set (colman always sets one),
end-of-file on the server pipe makes ``select`` report the pipe readable and ``os.read`` return nothing, over and
over, so a Unity process that dies during a step costs the whole timeout (100 s) at 100% CPU, and ai2thor's own
crash branch (an empty header) is never reached. :class:`WatchfulFifoServer` reads the same wire format, but ends
the read as soon as the pipe reaches end-of-file or the Unity process has exited, raising :class:`UnityExited`
with the process's exit status; a Unity process that is alive but silent still gets the timeout. Because the
empty-header branch is never reached, ai2thor's restart after a SIGSEGV/SIGABRT (``RestartError``, with a new Unity
process and a scene reload in the middle of an episode) does not happen either: colman fails the step instead.

Raised inside ``Controller.step``, UnityExited is wrapped by ai2thor into a RuntimeError (after it stopped its
server); :func:`unity_exit` finds it again in the exception chain, or reads the exit status from the process.
Also here: killing Unity and removing the FIFOs (:func:`cleanup`), and reading Unity's refusal of an action.
"""

from __future__ import annotations

import os
import select
import signal
import struct
import time
from typing import Any

#: How often a read that waits for Unity checks that the process is still alive (seconds).
POLL_S = 0.25
#: After end-of-file, how long to wait for the Unity process to exit so its status can be reported (seconds).
EXIT_GRACE_S = 5.0


class UnityExited(RuntimeError):
    """The Unity process ended (or closed its pipe) while ai2thor waited for its answer."""

    def __init__(self, returncode: int | None) -> None:
        self.returncode = returncode
        super().__init__(f"AI2-THOR's Unity process {describe_exit(returncode)}")


def describe_exit(returncode: int | None) -> str:
    """How a Unity process ended, in words: ``exited with code 3``, ``was killed by SIGKILL (-9)``."""
    if returncode is None:
        return "closed its connection to colman"
    if returncode >= 0:
        return f"exited with code {returncode}"
    try:
        name = signal.Signals(-returncode).name
    except ValueError:
        name = f"signal {-returncode}"
    why = {
        "SIGKILL": " (someone killed it, or the kernel's out-of-memory killer)",
        "SIGSEGV": " (Unity crashed)",
        "SIGABRT": " (Unity crashed)",
        "SIGBUS": " (Unity crashed)",
    }.get(name, "")
    return f"was killed by {name} ({returncode}){why}"


def in_chain(error: BaseException | None, kind: type[BaseException]) -> BaseException | None:
    """The first exception of type ``kind`` in ``error``'s cause/context chain (ai2thor re-raises its own types)."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, kind):
            return error
        error = error.__cause__ or error.__context__
    return None


def unity_exit(error: BaseException | None, proc: Any) -> tuple[bool, int | None]:
    """(whether the Unity process is gone, its exit status if known), from an exception chain and the process.

    A hang (TimeoutError) is not an exit even though ai2thor kills the process after it: callers check that first.
    """
    exited = in_chain(error, UnityExited)
    if isinstance(exited, UnityExited):
        return True, exited.returncode  # as seen when it ended, before ai2thor's clean-up killed anything
    code = proc.poll() if proc is not None else None
    return code is not None, code


def _wait_exit(proc: Any, seconds: float) -> int | None:
    if proc is None:
        return None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        code = proc.poll()
        if code is not None:
            return code
        time.sleep(0.02)
    return proc.poll()


_SERVER_CLASS: type | None = None


def watchful_server_class() -> type:
    """``ai2thor.fifo_server.FifoServer`` with :meth:`_read_with_timeout` replaced (imported on first use)."""
    global _SERVER_CLASS
    if _SERVER_CLASS is None:
        from ai2thor.fifo_server import FifoServer  # start-up time: ai2thor loads only for the AI2-THOR backend

        class WatchfulFifoServer(FifoServer):  # type: ignore[misc]
            unity_proc: Any = None  # set by Controller._start_unity_thread

            def _read_with_timeout(self, server_pipe: Any, message_size: int, timeout: float | None) -> bytes:
                """Read exactly ``message_size`` bytes, or raise UnityExited / TimeoutError.

                Always reads the file descriptor directly (never the buffered file object), as ai2thor does
                whenever a timeout is set, so no byte can sit in a Python buffer unseen by ``select``.
                """
                fd = server_pipe.fileno()
                deadline = None if timeout is None else time.monotonic() + timeout
                parts: list[bytes] = []
                left = message_size
                while left > 0:
                    wait = POLL_S if deadline is None else max(0.0, min(POLL_S, deadline - time.monotonic()))
                    readable, _, _ = select.select([fd], [], [], wait)
                    if readable:
                        part = os.read(fd, left)
                        if not part:  # end-of-file: every writer (Unity) closed the pipe
                            raise UnityExited(_wait_exit(self.unity_proc, EXIT_GRACE_S))
                        parts.append(part)
                        left -= len(part)
                        continue
                    proc = self.unity_proc
                    if proc is not None and proc.poll() is not None:
                        raise UnityExited(proc.returncode)
                    if deadline is not None and time.monotonic() >= deadline:
                        raise TimeoutError(f"Reading from AI2-THOR backend timed out (using {timeout}s) timeout.")
                return b"".join(parts)

        _SERVER_CLASS = WatchfulFifoServer
    return _SERVER_CLASS


# ----------------------------------------------------------------------------------------------- clean-up


def unblock_fifos(controller: Any) -> None:
    """Wake a thread blocked opening either FIFO, and feed it an empty message so it stops reading at once."""
    server = getattr(controller, "server", None)
    if server is None:
        return
    eom = struct.pack("!BI", 255, 0)  # FieldType.END_OF_MESSAGE with no body (fifo_server.py)
    for path, flags in ((server.server_pipe_path, os.O_WRONLY), (server.client_pipe_path, os.O_RDONLY)):
        try:
            fd = os.open(path, flags | os.O_NONBLOCK)
        except OSError:  # no FIFO yet, or nobody waiting on it
            continue
        try:
            if flags == os.O_WRONLY:
                os.write(fd, eom)
        except OSError:
            pass
        finally:
            os.close(fd)


def kill_unity(controller: Any) -> None:
    """SIGKILL the controller's Unity process if it still runs, and reap it."""
    server = getattr(controller, "server", None)
    proc = getattr(server, "unity_proc", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        try:
            proc.wait(5)
        except Exception:  # noqa: BLE001 - best effort; the process is killed either way
            pass


def cleanup(controller: Any) -> None:
    """Kill Unity, close and remove the FIFOs, release the build lock."""
    if controller is None:
        return
    kill_unity(controller)
    server = getattr(controller, "server", None)
    if server is not None:
        for pipe in ("server_pipe", "client_pipe"):
            f = getattr(server, pipe, None)
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        tmp = getattr(server, "tmp_dir", None)
        if tmp is not None and hasattr(tmp, "cleanup"):
            tmp.cleanup()
    build = getattr(controller, "_build", None)
    if build is not None and hasattr(build, "unlock"):
        build.unlock()


def refusal(controller: Any, before: Any = None) -> str | None:
    """Unity's error message when its last answer (newer than ``before``) was a failed action, else None.

    ai2thor raises for a failed Initialize or ChangeResolution during start-up and reset (``raise_for_failure``):
    a RuntimeError carrying Unity's message, or a ValueError for its InvalidArgument-like codes. Callers tell it
    apart from a crash by the Unity process still running.
    """
    event = getattr(controller, "last_event", None)
    if event is None or event is before:
        return None
    meta = getattr(event, "metadata", None) or {}
    if meta.get("lastActionSuccess", True):
        return None
    action = meta.get("lastAction") or "an action"
    return f"{action}: {' '.join(str(meta.get('errorMessage') or meta.get('errorCode') or 'failed').split())[:300]}"
