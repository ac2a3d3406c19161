"""Native thread counts that colman chooses for each of its processes, whatever the environment says.

torch (OpenMP) and numpy (OpenBLAS, MKL) start one compute thread per core unless told otherwise. colman's
processes run small models on one observation at a time (evaluation, A3C workers, validation, collection), where
extra threads win nothing and, on a machine whose cores are busy (other jobs, the other workers of the same pool),
spin-wait for each other: ``colman eval`` as typed took ten times as long as with ``OMP_NUM_THREADS=1`` on a loaded
2-core machine. So each process pins its own count here instead of leaving it to the shell; parallelism comes from
processes (``--workers``), as in the A3C design of Cordial Sync's code, where every worker sets one torch thread.

:func:`pin_environment` runs first in the ``colman`` console script, before torch or numpy is imported, so their
thread pools start at the chosen size and every child process (spawned workers inherit the environment) does too;
:func:`use_threads` sets torch's count in a process where torch may already be loaded (library callers, workers).
"""

from __future__ import annotations

import os
import sys

#: The variables that size the native thread pools of torch (OpenMP, MKL) and numpy (OpenBLAS, MKL, Accelerate).
NATIVE_THREAD_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)

#: Threads per process of each role: batch-1 inference and simulation are single-threaded work.
ROLE_THREADS = {"eval": 1, "worker": 1, "validation": 1, "collect": 1, "train": 1}


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity mask: a SLURM or cgroup allocation), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def pin_environment(threads: int = 1) -> None:
    """Set every native thread-pool variable to ``threads`` for this process and the ones it starts.

    Effective for pools created afterwards (call it before importing torch or numpy); :func:`use_threads` covers a
    torch already loaded.
    """
    for name in NATIVE_THREAD_VARS:
        os.environ[name] = str(threads)
    use_threads(threads, load=False)


def use_threads(threads: int, *, load: bool = True) -> int:
    """Set torch's intra-op thread count (and inter-op, where it is still settable); returns the count set.

    ``load=False`` leaves a torch that is not imported yet alone (it reads the environment when it loads).
    """
    threads = max(1, int(threads))
    if not load and "torch" not in sys.modules:
        return threads
    import torch  # start-up time: torch loads only when asked, after the thread counts are pinned

    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
    try:
        torch.set_num_interop_threads(1)  # settable once, before any inter-op work; later calls raise
    except RuntimeError:
        pass
    return threads


def threads_for(role: str) -> int:
    """The thread count of a process of ``role``: one of :data:`ROLE_THREADS`, or ``"rank"`` (a torch.distributed
    rank, which batches its updates: its share of the CPUs: SLURM's allocation per task, or the CPUs it may use
    divided among torchrun's ranks on the node)."""
    if role == "rank":
        slurm = os.environ.get("SLURM_CPUS_PER_TASK", "")
        if slurm.isdigit() and int(slurm) > 0:
            return min(int(slurm), available_cpus())
        local = os.environ.get("LOCAL_WORLD_SIZE", "")
        return max(1, available_cpus() // (int(local) if local.isdigit() and int(local) > 0 else 1))
    return ROLE_THREADS[role]


def pin_role(role: str) -> int:
    """Pin this process (environment and torch) to its role's count; returns it."""
    n = threads_for(role)
    for name in NATIVE_THREAD_VARS:
        os.environ[name] = str(n)
    return use_threads(n, load=False)
