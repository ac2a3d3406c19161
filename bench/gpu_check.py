"""The steps of scripts/gpu_check.sh (``make gpu-check``, docs/train.md), one per call, each writing
``OUT/parts/<step>.json``; the script runs each under its own time limit.

- ``env``: Python, torch, CUDA and the GPU; whether colman and the packages it imports load;
- ``ceilings``: the learner's own ceiling (bench/_ceilings.py: the model's forward+backward over a rollout, 50
  joint steps, no simulator) at every shape the trained runs use;
- ``cnn``, ``cnn-amp``, ``clip``: trained agent-steps/s of ``colman train --trainer batched`` on the embedded
  simulator, one run per setting (CNN-D at --envs 16/64/256 with 0 and 14 sampler processes, float32 or ``--amp``;
  CLIP-D-WT with a randomly initialised colman-clip-s at one setting), each stopped at its share of the step's
  time, timed per rollout as bench/_interleave.py does (no ceiling rollouts between) from its second rollout, with
  the GPU's utilisation sampled meanwhile; and the hours 100k episodes take at that rate.

bench/_gpu_report.py, the last step, turns them into ``OUT/gpu-check.json`` and ``OUT/gpu-check.md``.
``--device cpu`` is the dry run: the same steps at tiny sizes (2 environments, 0 and 1 sampler, two static rooms,
one counted rollout per run, the tiny CLIP), which the tests run on a machine without a GPU.

The trained runs follow configs/paper/CNN-D.toml and CLIP-D-WT.toml (their [task] and [model]) with the batched
learner's defaults, as bench/train.py times it: the policy acts and the expert plans every step for the imitation
loss (DAgger past its warm start), no validation, no emissions tracking (CodeCarbon is not on the GPU machine).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _ceilings import ROLLOUT, batched_ceiling  # noqa: E402
from _common import machine  # noqa: E402
from _interleave import Interleaved, interleaved  # noqa: E402
from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, TaskConfig  # noqa: E402
from colman.config.core import load_config_file  # noqa: E402
from colman.config.settings import TrainSettings  # noqa: E402
from colman.rl.loop import Trainer  # noqa: E402
from colman.rl.strategies.batched.learner import BatchedLearner  # noqa: E402
from colman.rl.strategies.batched.samplers import resolve_samplers  # noqa: E402
from colman.threads import available_cpus  # noqa: E402
from colman.tracking.atomic import atomic_write_json  # noqa: E402
from colman.tracking.run import open_run  # noqa: E402

PAPER = HERE.parent / "configs" / "paper"
AUTO = -1  # --samplers auto: one per CPU after two for the learner (14 on 16 CPUs)
WARM = 1  # rollouts left out of each trained rate: CUDA's first kernels, the sampler processes' start, first rooms


@dataclass(frozen=True)
class Case:
    """One trained run: the paper experiment, --envs, --samplers, --amp."""

    experiment: str  # CNN-D | CLIP-D-WT
    envs: int
    samplers: int
    amp: bool


@dataclass(frozen=True)
class Sizes:
    envs: tuple[int, ...]  # CNN-D
    samplers: tuple[int, ...]
    clip: Case
    clip_model: str  # an open_clip config colman ships, random init
    rows: tuple[int, int]  # counted rollouts per run: at least, at most (then its time share decides)
    ceiling_rollouts: int
    task: dict[str, Any] = field(default_factory=dict)  # over the paper's [task]
    rollout: int | None = None  # --rollout (None: 50, the reference's)


SIZES = {
    "cuda": Sizes((16, 64, 256), (0, AUTO), Case("CLIP-D-WT", 32, AUTO, True), "colman-clip-s", (1, 10_000), 3),
    # the dry run: two static rooms, episodes of 24 agent-steps, rollouts of 6 joint steps
    "cpu": Sizes((2,), (0, 1), Case("CLIP-D-WT", 2, 0, False), "colman-clip-tiny", (1, 1), 1,
                 {"scenes": "FloorPlan201,FloorPlan202", "scene_type": "static", "max_agent_steps": 24}, 6),
}  # fmt: skip


def cases(device: str, group: str) -> list[Case]:
    """The trained runs of one step: ``cnn`` (float32), ``cnn-amp`` or ``clip``."""
    s = SIZES[device]
    if group == "clip":
        return [s.clip]
    amp = group == "cnn-amp"
    # the sampler processes first: the setting the goal is stated for
    return [Case("CNN-D", n, k, amp) for k in sorted(s.samplers, key=lambda k: k != AUTO) for n in s.envs]


def model_config(case: Case, device: str) -> ModelConfig:
    paper = load_config_file(PAPER / f"{case.experiment}.toml")
    if case.experiment.startswith("CLIP"):
        from colman.finetune.models import resolve_model  # registers the open_clip configs colman ships

        name = resolve_model(SIZES[device].clip_model)
        return ModelConfig.from_dict(paper["model"], clip_model=name, clip_pretrained="none")
    return ModelConfig.from_dict(paper["model"])


def settings(case: Case, device: str, runs: Path, name: str) -> TrainSettings:
    paper, sizes = load_config_file(PAPER / f"{case.experiment}.toml"), SIZES[device]
    # the A3C update with the reference's 50-step rollouts (unless the size says less): the throughput figures
    # this check has always reported; the default PPO recipe's learning per hour is bench/learn.py's measure
    train = A3CConfig(episodes=100_000, trainer="batched", algo="a3c", rollout=sizes.rollout or 50, envs=case.envs,
                      samplers=case.samplers, device=device, amp=case.amp, log_every=10_000, val_every=0,
                      checkpoint_every=1_000_000)  # fmt: skip
    return TrainSettings.from_configs(
        {
            "run": RunConfig(name=name, runs_dir=str(runs), seed=1),
            "task": TaskConfig.from_dict({**paper["task"], **sizes.task}),
            "model": model_config(case, device),
            "train": train,
            "dagger": DaggerConfig(warm_episodes=0),
            "emissions": EmissionsConfig(emissions=False),
        }
    )


# ---- GPU utilisation -------------------------------------------------------------------------------------------
def _nvidia_smi() -> float | None:
    out = subprocess.run(["nvidia-smi", "--query-gpu=utilization.gpu", "--format=csv,noheader,nounits", "-i",
                          str(torch.cuda.current_device())], capture_output=True, text=True, timeout=5)  # fmt: skip
    return float(out.stdout.split()[0]) if out.returncode == 0 and out.stdout.strip() else None


def utilisation_reader(device: str) -> tuple[Callable[[], float | None] | None, str]:
    """A function that reads the GPU's utilisation (%), and how it reads it (or why there is none)."""
    if device != "cuda":
        return None, "none on the CPU"
    for how, read in (
        ("torch.cuda.utilization (NVML)", lambda: float(torch.cuda.utilization())),
        ("nvidia-smi", _nvidia_smi),
    ):
        try:
            if read() is not None:
                return read, how
        except Exception:  # no NVML bindings, no nvidia-smi: try the next one
            continue
    return None, "neither NVML (torch.cuda.utilization) nor nvidia-smi answered"


@contextmanager
def sampled(
    read: Callable[[], float | None] | None, armed: Callable[[], bool], every: float = 0.25
) -> Iterator[list[float]]:
    """GPU utilisation samples taken every ``every`` s in a thread while ``armed()``."""
    samples: list[float] = []
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(every):
            if armed():
                try:
                    value = read() if read else None
                except Exception:
                    value = None
                if value is not None:
                    samples.append(value)

    thread = threading.Thread(target=loop, daemon=True)
    if read is not None:
        thread.start()
    try:
        yield samples
    finally:
        stop.set()
        if read is not None:
            thread.join(timeout=10)


@contextmanager
def stopping(rec: Interleaved, rows: tuple[int, int], share_end: float, hard_end: float) -> Iterator[None]:
    """Within the block, the batched learner reports "no more episodes" (the run ends as a finished one) once it has
    ``rows[0]`` counted rollouts and another would end after its time share or ``rows[1]`` are counted, or when
    another would end after ``hard_end`` (the next rollout is taken to last as long as the last one)."""
    inner = BatchedLearner.rollout

    def rollout(self: BatchedLearner, count: bool = True) -> tuple[bool, list[Any]]:
        t0 = time.perf_counter()
        more, ended = inner(self, count)
        counted, now = len(rec.rows) - WARM, time.perf_counter()
        next_end = now + (now - t0)
        if next_end >= hard_end or (counted >= rows[0] and (next_end >= share_end or counted >= rows[1])):
            return False, ended
        return more, ended

    BatchedLearner.rollout = rollout  # type: ignore[method-assign]
    try:
        yield
    finally:
        BatchedLearner.rollout = inner  # type: ignore[method-assign]


def trained(case: Case, device: str, runs: Path, share_end: float, hard_end: float) -> dict[str, Any]:
    """One timed run of ``case``: agent-steps/s over its rollouts after the first ``WARM``, GPU utilisation."""
    name = f"{case.experiment}-n{case.envs}-k{case.samplers}" + ("-amp" if case.amp else "")
    cfg = settings(case, device, runs, name)
    read, how = utilisation_reader(device)
    if device == "cuda":
        torch.cuda.init()
        torch.cuda.reset_peak_memory_stats()
    t0 = time.perf_counter()
    with interleaved(lambda: None, 0, 0) as rec, stopping(rec, SIZES[device].rows, share_end, hard_end):
        with sampled(read, lambda: len(rec.rows) >= WARM) as samples, open_run("train", cfg, tensorboard=False) as run:
            Trainer(cfg, run, progress=False).train()
    counted = Interleaved(0, WARM, rec.rows[WARM:])
    rate = counted.trained() if counted.rows else None
    out: dict[str, Any] = {
        **asdict(case),
        "samplers": resolve_samplers(case.samplers, case.envs, available_cpus()),
        "precision": "bfloat16 (--amp)" if case.amp else "float32",
        "setting": {
            "scenes": cfg.task.scenes,
            "scene_type": cfg.task.scene_type,
            "rollout": cfg.train.rollout,
            "max_agent_steps": cfg.task.max_agent_steps,
            "model": cfg.model.encoder + (f" {cfg.model.clip_model} text" if cfg.model.encoder == "clip" else ""),
        },  # fmt: skip
        "agent_steps_per_s": rate,
        "rollouts_counted": len(counted.rows),
        "counted_seconds": sum(r[1] for r in counted.rows),
        "run_seconds": time.perf_counter() - t0,
        "gpu_utilisation_pct": sum(samples) / len(samples) if samples else None,
        "gpu_utilisation_samples": len(samples),
        "gpu_utilisation_how": how,
        "gpu_memory_peak_gib": torch.cuda.max_memory_allocated() / 2**30 if device == "cuda" else None,
    }
    for steps in (200, 500):
        out[f"hours_100k_episodes_at_{steps}_agent_steps"] = 100_000 * steps / rate / 3600 if rate else None
    return out


# ---- the steps -------------------------------------------------------------------------------------------------
def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def step_env(device: str) -> tuple[dict[str, Any], int]:
    env: dict[str, Any] = {"python": platform.python_version(), "executable": sys.executable, "machine": machine(),
                           "cpus_usable": available_cpus(), "torch": torch.__version__, "torch_cuda": torch.version.cuda,
                           "cuda_available": torch.cuda.is_available()}  # fmt: skip
    problems = []
    if torch.cuda.is_available():
        p = torch.cuda.get_device_properties(0)
        env.update(gpu=p.name, gpus=torch.cuda.device_count(), gpu_memory_gib=p.total_memory / 2**30,
                   capability=f"sm_{p.major}{p.minor}", cudnn=torch.backends.cudnn.version(),
                   bf16=torch.cuda.is_bf16_supported())  # fmt: skip
        try:
            smi = subprocess.run(["nvidia-smi", "--query-gpu=driver_version", "--format=csv,noheader"],
                                 capture_output=True, text=True, timeout=10)  # fmt: skip
            env["driver"] = smi.stdout.strip().splitlines()[0] if smi.returncode == 0 and smi.stdout.strip() else None
        except (OSError, subprocess.SubprocessError):
            env["driver"] = None
    elif device == "cuda":
        problems.append("torch sees no CUDA device (a CPU-only torch build, or no GPU visible)")
    env["packages"] = {d: _version(d) for d in ("numpy", "open_clip_torch", "ftfy", "pettingzoo", "gymnasium",
                                                "torchvision", "typer", "rich", "tensorboard", "codecarbon")}  # fmt: skip
    # what the wheels step installed: the first PYTHONPATH folder is the script's --target
    site = Path((os.environ.get("PYTHONPATH") or "").split(os.pathsep)[0] or ".")
    env["wheel_packages"] = sorted(d.name.removesuffix(".dist-info") for d in site.glob("*.dist-info"))
    env["imports"] = {}
    for mod in ("colman", "colman.cli.app", "colman.tasks.env", "colman.rl.loop", "open_clip"):
        try:
            m = importlib.import_module(mod)
            env["imports"][mod] = str(Path(m.__file__ or "").parent)
        except Exception as e:  # what a missing wheel looks like
            env["imports"][mod] = None
            problems.append(f"import {mod} failed: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
    import colman

    env["colman"] = colman.__version__
    env["notes"] = (
        ["codecarbon is not installed: the check trains with emissions off"] if not _version("codecarbon") else []
    )
    env["problems"] = problems
    gpu = (
        f"{env.get('gpu')} ({env.get('gpu_memory_gib', 0):.0f} GiB, {env.get('capability')})"
        if env.get("gpu")
        else "no GPU"
    )
    print(f"python {env['python']}, torch {env['torch']} (CUDA {env['torch_cuda']}), {gpu}, "
          f"{env['cpus_usable']} CPUs, colman {env['colman']} from {env['imports'].get('colman')}")  # fmt: skip
    for p in problems:
        print(f"gpu_check: {p}", file=sys.stderr)
    return env, 1 if problems else 0


def step_ceilings(device: str, budget: float) -> dict[str, Any]:
    """The model's own forward+backward at each trained run's shape (its envs and precision; CLIP: new frames)."""
    end, s, rows = time.perf_counter() + budget, SIZES[device], []
    shapes = [(Case("CNN-D", n, 0, amp)) for amp in (False, True) for n in s.envs] + [s.clip]
    for case in shapes:
        row: dict[str, Any] = {"experiment": case.experiment, "envs": case.envs, "amp": case.amp}
        if time.perf_counter() >= end:
            rows.append({**row, "agent_steps_per_s": None, "error": "not measured: the step's time was up"})
            continue
        try:
            fresh = case.experiment.startswith("CLIP")  # the frozen CLIP's cache would make repeated frames free
            rate = batched_ceiling(case.envs, s.ceiling_rollouts, case.amp, model=model_config(case, device),
                                   device=device, fresh=fresh, steps=s.rollout or ROLLOUT)  # fmt: skip
            rows.append({**row, "agent_steps_per_s": rate})
        except Exception as e:  # out of GPU memory at 256 environments, say: the other shapes still count
            rows.append({**row, "agent_steps_per_s": None, "error": f"{type(e).__name__}: {str(e)[:300]}"})
        print(
            f"ceiling {case.experiment} envs {case.envs}{' --amp' if case.amp else ''}: {rows[-1]['agent_steps_per_s']}"
        )
    return {"rows": rows}


def weight(case: Case) -> int:
    """A run's share of its step's time: its start-up, then a rollout's steps (256 environments' take longest)."""
    return 32 + case.envs


def step_train(device: str, group: str, budget: float, out_file: Path) -> dict[str, Any]:
    """The trained runs of ``group``, each given its share (:func:`weight`) of what is left of ``budget`` when it
    starts; the results are written after each run."""
    start = time.perf_counter()
    hard_end, todo, rows = start + budget, cases(device, group), []
    with tempfile.TemporaryDirectory(prefix="colman-gpu-check-") as tmp:
        for i, case in enumerate(todo):
            now = time.perf_counter()
            share_end = now + (hard_end - now) * weight(case) / sum(weight(c) for c in todo[i:])
            if now >= hard_end:
                rows.append({**asdict(case), "agent_steps_per_s": None, "error": "not run: the step's time was up"})
                continue
            try:
                rows.append(trained(case, device, Path(tmp), share_end, hard_end))
            except Exception as e:
                rows.append({**asdict(case), "agent_steps_per_s": None, "error": f"{type(e).__name__}: {str(e)[:300]}"})
            print(f"trained {case}: {rows[-1]['agent_steps_per_s']} agent-steps/s", flush=True)
            atomic_write_json(out_file, {"rows": rows, "complete": False})
    return {"rows": rows, "complete": True}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"gpu_check: error: {message}", file=sys.stderr)
        sys.exit(2)


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(description=__doc__.splitlines()[0])
    parser.add_argument("step", choices=("env", "ceilings", "cnn", "cnn-amp", "clip"))
    parser.add_argument("--device", choices=("cuda", "cpu"), required=True)
    parser.add_argument("--out", type=Path, required=True, help="the check's folder (parts/ holds each step's file)")
    parser.add_argument("--budget", type=float, default=60.0, help="seconds this step may measure for")
    args = parser.parse_args(argv)
    parts = args.out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    if args.device == "cuda" and not torch.cuda.is_available() and args.step != "env":
        print("gpu_check: error: torch sees no CUDA device; run the dry run with --device cpu", file=sys.stderr)
        return 1
    rc = 0
    if args.step == "env":
        result, rc = step_env(args.device)
    elif args.step == "ceilings":
        result = step_ceilings(args.device, args.budget)
    else:
        result = step_train(args.device, args.step, args.budget, parts / f"{args.step}.json")
    atomic_write_json(parts / f"{args.step}.json", result)
    return rc


if __name__ == "__main__":
    sys.exit(main())
