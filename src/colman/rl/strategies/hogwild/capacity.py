"""How many hogwild worker processes this machine can run: a count far above its CPUs or memory is refused.

Each worker is a whole Python process with torch, its own copy of the model (and its gradients) and its own
simulator, so ``--workers 64`` on a 2-core machine starts 64 such processes: they fill the memory, the load
goes to 60, and nothing (Ctrl-C included) gets CPU time. The count is refused before the run starts rather
than clamped: it decides how the run trains (how stale the hogwild updates are, how many episodes run at once)
and is recorded with the run, so silently training with another count would hide the mistake in a batch job.
"""

from __future__ import annotations

from pathlib import Path

from torch import nn

from colman.errors import ConfigError
from colman.threads import available_cpus

#: Memory of one worker process besides its model copy and gradients: Python, torch, open_clip and the embedded
#: simulator: a little under a FurnLift CNN worker's private memory (USS, from /proc/PID/smaps_rollup of a running
#: worker; bench/README.md logs the figure).
WORKER_BASE_BYTES = 520 * 2**20
#: Workers per usable CPU above which a count is refused: hogwild workers time-share the cores, a few per core
#: still keeps them busy (while one waits for the simulator), many more only thrash.
WORKERS_PER_CPU = 4


def available_memory() -> int | None:
    """Bytes of memory a new process can still use: MemAvailable, capped by a cgroup v2 limit (a container, a
    SLURM job); None where neither can be read."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = Path("/sys/fs/cgroup/memory.current").read_text().strip()
        if limit != "max":
            room = max(int(limit) - int(used), 0)
            avail = room if avail is None else min(avail, room)
    except (OSError, ValueError):
        pass
    return avail


def worker_memory(model: nn.Module) -> int:
    """Estimated resident bytes of one worker: the base process plus its local model copy and its gradients."""
    params = sum(p.numel() * p.element_size() for p in model.parameters())
    trainable = sum(p.numel() * p.element_size() for p in model.parameters() if p.requires_grad)
    return WORKER_BASE_BYTES + params + trainable


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"


def check_worker_count(
    workers: int, model: nn.Module, *, extra: int = 0, cpus: int | None = None, available: int | None = None
) -> None:
    """Refuse ``workers`` (plus ``extra`` processes of the same size, e.g. validation) when it is more than
    :data:`WORKERS_PER_CPU` per usable CPU or needs more memory than is available; the message says what it would
    need and the largest count that fits."""
    cpus = available_cpus() if cpus is None else cpus
    available = available_memory() if available is None else available
    per = worker_memory(model)
    fits = WORKERS_PER_CPU * cpus
    problems = []
    if workers > fits:
        problems.append(f"{cpus} usable CPU(s) (at most {WORKERS_PER_CPU} workers per CPU)")
    if available is not None:
        need = (workers + extra) * per
        by_memory = max(available // per - extra, 0)
        if need > available:
            problems.append(
                f"{_gib(need)} of memory ({workers + extra} x {per / 2**20:.0f} MiB), {_gib(available)} free"
            )
        fits = min(fits, by_memory)
    if problems:
        hint = f"pass --workers {fits} or fewer" if fits >= 1 else "free some memory, or use --serial"
        raise ConfigError(f"--workers {workers} is too many for this machine: {'; '.join(problems)}; {hint}")
