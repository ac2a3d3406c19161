"""``colman hpc-pack``: write the cluster bundle (a folder and the same folder as .tar.gz).

The bundle is assembled in a hidden staging folder next to ``--out`` and renamed into place when complete, so
an interrupted or failed pack leaves nothing behind and an existing bundle is never overwritten.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import secrets
import shlex
import shutil
import signal
import subprocess
import sys
import tarfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import colman
from colman.config.hpc import HpcConfig
from colman.config.hpc_validate import clip_spec
from colman.errors import ConfigError, RunExistsError
from colman.hpc import render, wheel
from colman.hpc.prefetch import known_clip_weights
from colman.paths import folder_target
from colman.tracking.atomic import atomic_open, atomic_write_text

JOBS = ("collect", "finetune-clip", "train", "eval", "train-multinode")


@dataclass(frozen=True)
class Bundle:
    dir: Path
    tarball: Path
    files: tuple[str, ...]


def ai2thor_commit() -> str:
    """The AI2-THOR build commit the installed ai2thor package pins (what Controller() would download)."""
    import ai2thor._builds  # start-up time: ai2thor loads only for the AI2-THOR backend

    return str(ai2thor._builds.COMMIT_ID)


def _git_revision(checkout: Path | None) -> str:
    if checkout is None:
        return "unknown"
    try:
        rev = subprocess.run(
            ["git", "-C", str(checkout), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True, timeout=30
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(checkout), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=30,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not rev or not all(c in "0123456789abcdef" for c in rev):
        return "unknown"
    return rev + ("-dirty" if dirty else "")


#: What a bundle with GPUs adds to its train jobs: the batched learner on CUDA (one forward for N environments),
#: not the hogwild workers, which run batch 1 on the CPU and would leave the GPUs idle.
GPU_TRAIN_ARGS = ("--trainer", "batched", "--device", "cuda")
#: ... and to each rank of train-multinode.sbatch (--distributed runs the batched learner on every rank).
GPU_MULTINODE_ARGS = ("--device", "cuda")


def _trainer_values(cfg: HpcConfig) -> dict[str, str]:
    """How the bundle's train jobs train: the batched learner on CUDA with GPUs, colman's default without."""
    if cfg.gpus == 0:
        return {
            "TRAIN_ARGS": "",
            "TRAINER_SHORT": "colman train's default, the hogwild A3C workers on the CPU (the bundle has no GPUs)",
            "MULTINODE_ARGS": "",
            "MULTINODE_SHORT": "the CPU (the bundle has no GPUs)",
            "TRAINER_README": (
                "This bundle has no GPUs (`--gpus 0`), so `jobs/train.sbatch` runs `colman train`'s default trainer,\n"
                "the paper's hogwild A3C: one worker process per CPU core (`--workers`), batch-1 updates on the CPU.\n"
                "`jobs/train-multinode.sbatch` runs its `--distributed` ranks on the CPU."
            ),
        }
    return {
        "TRAIN_ARGS": render.quote_words(GPU_TRAIN_ARGS),
        "TRAINER_SHORT": "the batched learner on the GPU (" + " ".join(GPU_TRAIN_ARGS) + ")",
        "MULTINODE_ARGS": render.quote_words(GPU_MULTINODE_ARGS),
        "MULTINODE_SHORT": "one rank per GPU, each on its own (cuda:SLURM_LOCALID)",
        "TRAINER_README": (
            f"This bundle has GPUs ({cfg.gpus} per node), so `jobs/train.sbatch` runs the batched learner on the GPU:\n"
            f"`colman train {' '.join(GPU_TRAIN_ARGS)}` (the environments stepped in lockstep, one forward of the\n"
            "model for all of them per step, one update per rollout), not the hogwild CPU workers, which would leave\n"
            f"the GPU idle. `jobs/train-multinode.sbatch` runs `colman train --distributed {' '.join(GPU_MULTINODE_ARGS)}`"
            f" with\none rank per GPU ({cfg.ranks_per_node} per node), each rank on its own GPU (`cuda:SLURM_LOCALID`).\n"
            "Your arguments come after these options, so yours win: add the batched learner's (`--envs`, `--amp`,\n"
            "`--samplers`) after the script name, or pass `--trainer hogwild --device cpu` for the paper's A3C workers."
        ),
    }


def _values(cfg: HpcConfig, *, wheel_name: str, revision: str, commit: str) -> dict[str, str]:
    """Every placeholder value of the non-job templates."""
    bootstrap, _, ref = cfg.base_image.partition("://")
    if not ref:  # a local .sif base image
        bootstrap, ref = "localimage", cfg.base_image
    clip_args = [w for c in cfg.clip for w in ("--clip", c)]
    return {
        "VERSION": colman.__version__,
        "GIT_REVISION": revision,
        "DATE": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "BOOTSTRAP": bootstrap,
        "FROM": ref,
        "WHEEL": wheel_name,
        "AI2THOR_COMMIT": commit,
        "AI2THOR_COMMIT_Q": shlex.quote(commit),
        "AI2THOR_PLATFORM": cfg.ai2thor_platform,
        "AI2THOR_PLATFORM_Q": shlex.quote(cfg.ai2thor_platform),
        "CLIP_ARGS": render.quote_words(clip_args),
        "CLIP_LIST": ", ".join(cfg.clip),
        "REMOTE_Q": shlex.quote(cfg.remote or ""),
        "REMOTE_SHOWN": cfg.remote or "user@host:path",
        "PARTITION": cfg.partition or "(cluster default)",
        "ACCOUNT": cfg.account or "(your default)",
        "GPUS": str(cfg.gpus),
        "CPUS": str(cfg.cpus),
        "MEM": cfg.mem or "(partition default)",
        "TIME": cfg.time,
        "SIGNAL_SECS": str(cfg.signal_secs),
        "NODES": str(cfg.nodes),
        "RANKS_PER_NODE": str(cfg.ranks_per_node),
        "COLLECT_TASKS": str(cfg.collect_tasks),
        "MODULE_LIST": ", ".join(cfg.modules) or "(none)",
        "BIND_LIST": ", ".join(cfg.binds) or "(none)",
        "BASE_IMAGE": cfg.base_image,
        **_trainer_values(cfg),
    }


def _contents(cfg: HpcConfig, values: dict[str, str]) -> dict[str, str]:
    """Relative path -> text of every generated file."""
    files = {
        "colman.def": render.fill(render.template("colman.def"), values),
        "prefetch.sh": render.fill(render.template("prefetch.sh"), values),
        "copy.sh": render.fill(render.template("copy.sh"), values),
        "README.md": render.fill(render.template("README.md"), values),
    }
    for job in ("train", "eval", "finetune-clip"):
        files[f"jobs/{job}.sbatch"] = render.job_script(cfg, job, f"{job}.sbatch", values)
    files["jobs/collect.sbatch"] = render.job_script(cfg, "collect", "collect.sbatch", values, array=cfg.collect_tasks)
    files["jobs/train-multinode.sbatch"] = render.job_script(
        cfg, "train-mn", "train-multinode.sbatch", values, nodes=cfg.nodes, tasks_per_node=cfg.ranks_per_node
    )
    return files


def _write(path: Path, text: str, mode: int) -> None:
    atomic_write_text(path, text)
    os.chmod(path, mode)


@contextlib.contextmanager
def _sigterm_unwinds() -> Iterator[None]:
    """SIGTERM (kill, scancel) raises KeyboardInterrupt, so the clean-up below runs as it does for Ctrl-C.

    Without it the process dies at once and leaves the hidden staging folder (or a bundle without its tarball).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def write_bundle(cfg: HpcConfig, *, python: str = sys.executable) -> Bundle:
    """Write the bundle described by ``cfg``; see docs/hpc-pack.md for what it holds."""
    with _sigterm_unwinds():
        return _write_bundle(cfg, python=python)


def _write_bundle(cfg: HpcConfig, *, python: str) -> Bundle:
    out = Path(cfg.out).expanduser().absolute()
    tarball = out.with_name(out.name + ".tar.gz")
    for p in (out, tarball):
        if p.exists():
            raise RunExistsError(f"{p} already exists; choose another --out or remove it first; nothing was written")
    for c in cfg.clip:  # a misspelt MODEL:TAG fails here, not in prefetch.sh on the cluster
        known_clip_weights(*clip_spec(c))
    checkout = wheel.find_checkout()
    given = wheel.check_wheel(Path(cfg.wheel).expanduser()) if cfg.wheel else None
    if given is None and checkout is None:
        raise ConfigError(
            "colman is not running from a source checkout, so there is no wheel to build; pass --wheel "
            "FILE.whl; nothing was written"
        )
    folder_target(out.parent, "--out")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(
            f"cannot create {out.parent} ({e.strerror or e}); choose another --out; nothing was written"
        ) from None
    # named before it is made, and made inside the try: a SIGTERM that lands just after the folder appears (inside
    # tempfile.mkdtemp, before a try could start) must not leave it behind
    staging = out.parent / f".{out.name}.{secrets.token_hex(4)}.partial"
    try:
        staging.mkdir(mode=0o700)
        if given is not None:
            whl = staging / "wheels" / given.name
            whl.parent.mkdir()
            shutil.copy2(given, whl)
        else:
            assert checkout is not None
            whl = wheel.build_wheel(checkout, staging / "wheels", python=python)
        revision = _git_revision(checkout) if given is None else "prebuilt-wheel"
        commit = ai2thor_commit()
        values = _values(cfg, wheel_name=whl.name, revision=revision, commit=commit)
        files = _contents(cfg, values)
        files["constraints.txt"] = wheel.pinned_constraints(checkout)
        for rel, text in files.items():
            executable = rel.endswith((".sh", ".sbatch"))
            _write(staging / rel, text, 0o755 if executable else 0o644)
        for folder in ("logs", "runs", "data", "cache"):
            (staging / folder).mkdir()
        # `cd jobs && sbatch train.sbatch` makes SLURM open jobs/logs/...: without this link the job fails before
        # its first line runs, and leaves no log anywhere to say why.
        os.symlink("../logs", staging / "jobs" / "logs")
        manifest = {
            "colman_version": colman.__version__,
            "git_revision": revision,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "wheel": f"wheels/{whl.name}",
            "ai2thor_commit": commit,
            "jobs": [f"jobs/{j}.sbatch" for j in JOBS],
            "options": cfg.to_dict(),
        }
        _write(staging / "colman-bundle.json", json.dumps(manifest, indent=2) + "\n", 0o644)
        staging.chmod(0o755)
        os.rename(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    try:
        with atomic_open(tarball, "wb") as fh, tarfile.open(fileobj=fh, mode="w:gz") as tar:
            tar.add(out, arcname=out.name)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    listing = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    return Bundle(dir=out, tarball=tarball, files=tuple(listing))
