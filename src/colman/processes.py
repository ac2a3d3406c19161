"""Child processes that die with their parent.

Every worker process colman starts calls :func:`die_with_parent` first thing: the hogwild pool's workers
(:mod:`colman.rl.strategies.hogwild.pool`), the batched learner's sampler processes
(:mod:`colman.rl.strategies.batched.samplers`), ``colman collect``'s (:mod:`colman.data.collect`) and ``colman
eval``'s (:mod:`colman.evaluation.evaluator`), so a ``kill -9`` of the command takes them with it at once. A ``colman`` command that another colman job started
(``colman study run``'s commands, :data:`PARENT_ENV`) does the same with that job: :func:`join_parent_job`.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>

#: Set by a colman job in the environment of each ``colman`` command it starts as a part of it (``colman study
#: run``): the job's pid. Such a command dies with the job, and leaves saying how to continue to it.
PARENT_ENV = "COLMAN_PARENT_JOB"


def die_with_parent(parent_pid: int) -> str:
    """Make this process die as soon as ``parent_pid`` (its parent) does; returns the mechanism used.

    On Linux the kernel sends SIGKILL when the parent exits (``prctl(PR_SET_PDEATHSIG)``), whatever this process
    is doing. Elsewhere, or where prctl fails, a daemon thread checks the parent every 0.2 s and exits. A parent
    that died before this call is caught by the check right after.
    """
    how = "watchdog"
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
                how = "pdeathsig"
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        os._exit(1)
    if how == "watchdog":

        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(0.2)
            os._exit(1)

        threading.Thread(target=watch, name="colman-parent-watchdog", daemon=True).start()
    return how


def join_parent_job() -> bool:
    """In a ``colman`` command started by another colman job (:data:`PARENT_ENV`): die with that job, so that a
    ``kill -9`` of it leaves no command (nor the command's own workers) holding its runs. Whether it was one."""
    pid = os.environ.pop(PARENT_ENV, "")  # (this command's own processes are no part of that job's)
    if not pid.isdigit():
        return False
    die_with_parent(int(pid))
    return True
