"""``colman train --distributed``: the batched learner over torch.distributed ranks, launched by torchrun or srun.

The hogwild pool and ``--trainer batched`` run on one machine. This mode spreads training over several processes
(ranks), on one node or many, in lockstep: every rank runs the batched learner on its own environments (own
episodes, own sampling stream, own shard of the training scenes), the gradients are summed over the ranks in one
all-reduce, and every rank applies the same step to its own copy of the model, so the ranks hold identical
weights after every update (the strategy: :mod:`colman.rl.strategies.distributed.strategy`; the loop around it:
:class:`colman.rl.loop.Trainer`). Rank 0 alone opens the run directory, logs, validates and writes checkpoints;
a resumed run restarts every rank from rank 0's checkpoint.

This module is the launch side (the entry of ``colman train --distributed`` is
:func:`colman.rl.session.run_distributed`): who am I (rank, world size) and where do we meet (rendezvous), read
from the launcher's environment as habitat-lab's DD-PPO does:

- torchrun (or anything that sets ``RANK``, ``WORLD_SIZE``, ``MASTER_ADDR``, ``MASTER_PORT``): ``env://``;
- SLURM's srun: ``SLURM_PROCID``, ``SLURM_NTASKS`` (``SLURM_STEP_NUM_TASKS`` inside a step), ``SLURM_LOCALID``;
  the master address is ``MASTER_ADDR`` or the first host of the job's node list, the port ``MASTER_PORT`` or
  20000 + job id mod 20000 (the rule hpc-pack's ``train-multinode.sbatch`` uses when it exports them);
- neither: a group of one on localhost (the same code path, for trying the mode out).

Backend: NCCL when CUDA is available (one GPU per rank), else gloo; ``COLMAN_DIST_BACKEND=gloo|nccl`` overrides.
The model runs on ``--device`` (with CUDA: the rank's GPU, ``cuda:LOCAL_RANK``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import re
import socket
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

import colman.errors as errors
from colman.errors import ColmanError, ConfigError

#: SLURM rendezvous port when MASTER_PORT is not set: BASE + job id % RANGE (as train-multinode.sbatch).
SLURM_PORT_BASE, SLURM_PORT_RANGE = 20000, 20000
#: How long a rank waits for the others (rendezvous, every collective); a rank that died ends the job sooner.
TIMEOUT = _dt.timedelta(minutes=30)
BACKEND_ENV = "COLMAN_DIST_BACKEND"


@dataclass(frozen=True)
class Launch:
    """Where this process stands in the group, as the launcher said."""

    rank: int
    world_size: int
    local_rank: int
    master_addr: str
    master_port: int
    source: str  # "torchrun" | "slurm" | "single"


def first_host(nodelist: str) -> str:
    """The first host of a SLURM node list: ``node[03-05,9],gpu1`` -> ``node03``, ``a-[1-2]-b[7-8]`` -> ``a-1-b7``."""
    depth, end = 0, len(nodelist)
    for i, ch in enumerate(nodelist):
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            end = i
            break
    host = re.sub(r"\[([^\]]*)\]", lambda m: m.group(1).split(",")[0].split("-")[0], nodelist[:end].strip())
    if not host or "[" in host or "]" in host:
        raise ConfigError(f"cannot read the first host of SLURM node list {nodelist!r}; set MASTER_ADDR")
    return host


def slurm_port(job_id: str | None) -> int:
    """The rendezvous port of a SLURM job: 20000 + job id % 20000 (20000 without a job id)."""
    digits = re.match(r"\d+", job_id or "")
    return SLURM_PORT_BASE + (int(digits.group(0)) % SLURM_PORT_RANGE if digits else 0)


def _int(env: Mapping[str, str], key: str) -> int:
    try:
        return int(env[key])
    except ValueError:
        raise ConfigError(f"{key}={env[key]!r} is not an integer; check the launcher's environment") from None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def detect_launch(environ: Mapping[str, str] | None = None) -> Launch:
    """Rank, world size and rendezvous from torchrun's environment, else SLURM's, else a group of one."""
    env = os.environ if environ is None else environ
    if "RANK" in env and "WORLD_SIZE" in env:
        missing = [k for k in ("MASTER_ADDR", "MASTER_PORT") if not env.get(k)]
        if missing:
            raise ConfigError(f"RANK and WORLD_SIZE are set but {' and '.join(missing)} not; start with torchrun")
        launch = Launch(
            _int(env, "RANK"), _int(env, "WORLD_SIZE"), _int(env, "LOCAL_RANK") if "LOCAL_RANK" in env else 0,
            env["MASTER_ADDR"], _int(env, "MASTER_PORT"), "torchrun",
        )  # fmt: skip
    elif "SLURM_PROCID" in env and ("SLURM_STEP_NUM_TASKS" in env or "SLURM_NTASKS" in env):
        # inside an srun step SLURM_STEP_NUM_TASKS is the step's size; SLURM_NTASKS is the job's (the same with
        # a plain `srun colman train --distributed`). The batch script itself has no SLURM_STEP_* variables: there
        # a job of several tasks is one process, which would wait for the others until the timeout.
        if "SLURM_STEP_NUM_TASKS" not in env and _int(env, "SLURM_NTASKS") > 1:
            raise ConfigError(
                f"this job has {env['SLURM_NTASKS']} tasks but colman runs in the batch script, not under srun; "
                "start it with `srun colman train --distributed ...` (or use jobs/train-multinode.sbatch)"
            )
        world = _int(env, "SLURM_STEP_NUM_TASKS" if "SLURM_STEP_NUM_TASKS" in env else "SLURM_NTASKS")
        nodes = env.get("SLURM_STEP_NODELIST") or env.get("SLURM_JOB_NODELIST") or env.get("SLURM_NODELIST")
        addr = env.get("MASTER_ADDR") or first_host(nodes or "localhost")
        port = _int(env, "MASTER_PORT") if env.get("MASTER_PORT") else slurm_port(env.get("SLURM_JOB_ID"))
        local = _int(env, "SLURM_LOCALID") if "SLURM_LOCALID" in env else 0
        launch = Launch(_int(env, "SLURM_PROCID"), world, local, addr, port, "slurm")
    else:
        launch = Launch(0, 1, 0, "127.0.0.1", _free_port(), "single")
    if launch.world_size < 1 or not 0 <= launch.rank < launch.world_size:
        raise ConfigError(
            f"rank {launch.rank} of a group of {launch.world_size} ({launch.source}) makes no sense; "
            "check the launcher's RANK/WORLD_SIZE or SLURM_PROCID/SLURM_NTASKS"
        )
    if not 0 < launch.master_port < 65536:
        raise ConfigError(f"rendezvous port {launch.master_port} is not a TCP port; set MASTER_PORT to 1024-65535")
    return launch


def choose_backend(environ: Mapping[str, str] | None = None) -> str:
    """``nccl`` when CUDA is available, else ``gloo``; ``COLMAN_DIST_BACKEND`` overrides."""
    env = os.environ if environ is None else environ
    want = env.get(BACKEND_ENV, "auto").strip().lower() or "auto"
    if want not in ("auto", "gloo", "nccl"):
        raise ConfigError(f"{BACKEND_ENV}={want!r} is not a backend; use gloo, nccl or leave it unset (auto)")
    cuda = torch.cuda.is_available() and dist.is_nccl_available()
    if want == "nccl" and not cuda:
        raise ConfigError(f"{BACKEND_ENV}=nccl needs CUDA GPUs and an NCCL build of torch; use gloo on CPUs")
    return ("nccl" if cuda else "gloo") if want == "auto" else want


def scene_shard(scenes: list[str], rank: int, world: int) -> list[str]:
    """Rank ``rank``'s training scenes: every ``world``-th scene; one scene each when there are more ranks."""
    mine = scenes[rank::world]
    return mine or [scenes[rank % len(scenes)]]


@dataclass
class Group:
    """The initialised process group: this rank's place, the backend, and a gloo group for Python objects."""

    launch: Launch
    backend: str
    device: torch.device
    cpu: Any  # gloo group for objects (the default group itself under gloo)

    @property
    def rank(self) -> int:
        return self.launch.rank

    @property
    def world(self) -> int:
        return self.launch.world_size

    def share(self, make: Callable[[], Any] | None) -> Any:
        """Rank 0 computes ``make()`` and sends it to every rank; a ColmanError on rank 0 is raised on every rank."""
        box: list[Any] = [None]
        if self.rank == 0:
            assert make is not None
            try:
                box[0] = {"ok": make()}
            except ColmanError as e:
                dist.broadcast_object_list([{"error": (type(e).__name__, str(e))}], src=0, group=self.cpu)
                raise
        dist.broadcast_object_list(box, src=0, group=self.cpu)
        msg = box[0]
        if "error" in msg:
            name, text = msg["error"]
            cls = getattr(errors, name, ColmanError)
            raise (cls if isinstance(cls, type) and issubclass(cls, ColmanError) else ColmanError)(text)
        return msg["ok"]

    def barrier(self) -> None:
        dist.barrier(group=self.cpu)


@contextlib.contextmanager
def process_group(launch: Launch, backend: str) -> Iterator[Group]:
    """Join the group (every rank must), yield it, leave it. A rendezvous that fails is a one-line error."""
    if dist.is_initialized():
        raise ColmanError(
            "a torch.distributed process group is already initialised in this process; train once per process"
        )
    device = torch.device("cpu")
    if backend == "nccl":
        device = torch.device("cuda", launch.local_rank % max(torch.cuda.device_count(), 1))
        torch.cuda.set_device(device)
    # torchrun's agent may host the store on MASTER_PORT itself: env:// lets torch connect to it as a client
    init = "env://" if launch.source == "torchrun" else f"tcp://{launch.master_addr}:{launch.master_port}"
    try:
        dist.init_process_group(
            backend, init_method=init, rank=launch.rank, world_size=launch.world_size, timeout=TIMEOUT
        )
    except (RuntimeError, ValueError) as e:  # DistNetworkError / DistStoreError are RuntimeErrors
        first = (str(e).strip().splitlines() or [type(e).__name__])[0][:200]
        raise ColmanError(
            f"rank {launch.rank} cannot join the group at {launch.master_addr}:{launch.master_port} ({first}); "
            "check MASTER_ADDR/MASTER_PORT and that every rank was started"
        ) from None
    try:
        cpu = dist.group.WORLD if backend == "gloo" else dist.new_group(backend="gloo", timeout=TIMEOUT)
        yield Group(launch, backend, device, cpu)
    finally:
        dist.destroy_process_group()
