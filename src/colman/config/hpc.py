"""Settings of ``colman hpc-pack``: cluster resources, container base, what to prefetch."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config import hpc_validate as v
from colman.config.core import ConfigBase, option
from colman.errors import ConfigError


@dataclass(frozen=True)
class HpcConfig(ConfigBase):
    section = "hpc"

    out: str = option("hpc-bundle", "Folder to write the bundle into (also written as FOLDER.tar.gz); must not exist.")
    partition: str | None = option(
        None, "SLURM partition (or comma-separated partitions) for every job (default: the cluster's default)."
    )
    account: str | None = option(None, "SLURM account to charge (default: your default account).")
    gpus: int = option(1, "GPUs per node for every job (0: CPU only, no --nv in the container).", min=0, max=64)
    time: str = option("24:00:00", "Time limit of each job, HH:MM:SS or D-HH:MM:SS.")
    nodes: int = option(2, "Nodes for train-multinode.sbatch (the other jobs use one node).", min=1, max=4096)
    tasks_per_node: int = option(
        0,
        "train-multinode: processes per node (0: one per GPU, or one without GPUs; with GPUs it must be --gpus).",
        min=0,
        max=256,
    )
    cpus: int = option(8, "CPU cores per task (colman process).", min=1, max=1024)
    mem: str | None = option(None, "Memory per node, as SLURM writes it (32G, 500M); default: the partition's.")
    collect_tasks: int = option(
        4, "Tasks of the collect job array (each collects its own shard with its own seed).", min=1, max=10000
    )
    signal_secs: int = option(
        120,
        "Seconds before the time limit at which SLURM sends USR1, so colman checkpoints and the job requeues itself.",
        min=10,
        max=86400,
    )
    modules: list[str] = option([], "Environment module to load in every job, e.g. apptainer/1.3.4.", cli="module")
    binds: list[str] = option([], "Extra bind mount SRC:DST[:ro] for the container (absolute paths).", cli="bind")
    base_image: str = option(
        "docker://debian:bookworm-slim",
        "Base image of the container (Debian 12, Python 3.11, as colman is tested on; Vulkan is added in %post).",
    )
    clip: list[str] = option(
        ["ViT-B-32:openai"], "open_clip weights MODEL:TAG that prefetch.sh caches for the cluster."
    )
    ai2thor_platform: str = option(
        "CloudRendering",
        "AI2-THOR build that prefetch.sh caches (CloudRendering: headless Vulkan; Linux64: needs an X server).",
        choices=("CloudRendering", "Linux64"),
    )
    remote: str | None = option(None, "Default destination user@host:path of copy.sh (it also takes one as argument).")
    wheel: str | None = option(None, "A colman wheel to ship instead of building one from this checkout.")
    job_prefix: str = option("colman", "Prefix of the SLURM job names (colman-train, colman-collect, ...).")

    def validate(self) -> None:
        if self.partition is not None:
            v.slurm_name(self.partition, "--partition", allow_list=True)
        if self.account is not None:
            v.slurm_name(self.account, "--account")
        seconds = v.time_limit(self.time)
        if seconds <= self.signal_secs:
            raise ConfigError(
                f"--time {self.time} is not longer than --signal-secs {self.signal_secs}; the job "
                "would be told to checkpoint before it starts; give a longer --time or a smaller "
                "--signal-secs"
            )
        if self.gpus > 0 and self.tasks_per_node not in (0, self.gpus):
            raise ConfigError(
                f"--tasks-per-node {self.tasks_per_node} with --gpus {self.gpus}: train-multinode runs one rank per "
                f"GPU; drop --tasks-per-node or pass --tasks-per-node {self.gpus}"
            )
        if self.mem is not None:
            v.memory(self.mem)
        for m in self.modules:
            v.module_name(m)
        for b in self.binds:
            v.bind_spec(b)
        v.image_ref(self.base_image)
        if not self.clip:
            raise ConfigError("--clip needs at least one MODEL:TAG (the weights the jobs will load)")
        for c in self.clip:
            v.clip_spec(c)
        if self.remote is not None:
            v.remote(self.remote)
        v.job_prefix(self.job_prefix)
        if not self.out.strip():
            raise ConfigError("--out must name a folder")

    @property
    def time_seconds(self) -> int:
        return v.time_limit(self.time)

    @property
    def ranks_per_node(self) -> int:
        """Processes per node of the multi-node job."""
        return self.tasks_per_node or max(self.gpus, 1)
