"""The ``colman collect`` command around :mod:`colman.data.collect`: the run, the pre-checks, ``--verify``."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from colman.config.collect import CollectConfig
from colman.config.run import RunConfig
from colman.config.settings import CollectSettings
from colman.config.sim import SimConfig
from colman.data import dataset as ds
from colman.data.collect import CollectResult, collect_dataset
from colman.data.resume import collection_sim, is_foreign, make_plan, make_split, open_dataset, plan_differences
from colman.errors import DataError, RunExistsError
from colman.paths import folder_target
from colman.scenes import resolve_scenes
from colman.sim.thor_start import check_requirements, resolve_build
from colman.tracking.run import check_run_name, open_run


def run_collection(settings: CollectSettings, log: Callable[[str], None] = print) -> CollectResult:
    """``colman collect``: collect inside a run (run dir, config.json, metrics, emissions); the dataset goes to
    ``--out`` or RUN_DIR/dataset.

    Running the same command again resumes (the docs' promise): with ``--name`` of an existing collect run, that run
    is reopened (``resumes.jsonl``) and its dataset continued; collect has no ``--resume`` option of its own.
    """
    cfg, sim, run_cfg = settings.collect, settings.sim, settings.run
    resume = _existing_collect_run(run_cfg, cfg)
    default_out = Path(run_cfg.runs_dir) / str(run_cfg.name) / "dataset" if resume else None
    # fail on bad settings before a run directory is made (or an existing one is reopened)
    _precheck(cfg, sim, run_cfg.seed, Path(cfg.out) if cfg.out else default_out)
    with open_run("collect", settings, default_name="collect", resume=resume) as run:
        out = Path(cfg.out) if cfg.out else run.path("dataset")
        try:
            res = collect_dataset(cfg, sim, seed=run_cfg.seed, out=out, log=log)
        except KeyboardInterrupt:  # Ctrl-C / SIGTERM: finished shards are on disk; say how to continue
            log(f"collection interrupted; finished shards are kept in {out}: {_resume_hint(settings, out)}")
            raise
        run.log(
            0,
            {
                "collect/frames_new": res.frames_new,
                "collect/frames_total": res.frames_total,
                "collect/shards_new": res.shards_new,
                "perf/frames_per_s": res.frames_per_s,
            },
        )
        run.write_json("collect.json", {"out": str(out.resolve()), **res.__dict__, "frames_per_s": res.frames_per_s})
    state = "complete" if res.complete else f"unfinished ({_resume_hint(settings, out)})"
    log(
        f"{out}: {res.frames_total} frames, {state}; this run collected {res.frames_new} frames in "
        f"{res.seconds:.1f} s ({res.frames_per_s:.0f} frames/s); run directory {run.dir}"
    )
    return res


def _resume_hint(settings: CollectSettings, out: Path) -> str:
    if settings.collect.out or settings.run.name:
        return "resume it by running the same command again"
    return f"resume it by running the same command again with --out {out}"  # a new run would get a new dataset


def _existing_collect_run(run_cfg: RunConfig, cfg: CollectConfig) -> bool:
    """Whether ``--name`` names an existing collect run of the same ``--out`` (then it is resumed); RunExistsError
    for a run of another command or of another dataset."""
    if not run_cfg.name:
        return False
    d = Path(run_cfg.runs_dir) / check_run_name(run_cfg.name)
    if not d.is_dir() or not any(d.iterdir()):
        return False
    recorded: Any = None
    with contextlib.suppress(OSError, ValueError):
        recorded = json.loads((d / "config.json").read_text(encoding="utf-8"))
    recorded = recorded if isinstance(recorded, dict) else {}
    kind = recorded.get("kind")
    collect_cfg = (recorded.get("configs") or {}).get("collect")
    out = collect_cfg.get("out") if isinstance(collect_cfg, dict) else None
    if kind != "collect":
        what = f"a {kind} run" if isinstance(kind, str) else "not a collect run"
        raise RunExistsError(f"run {d} already exists ({what}); choose another --name")
    same = (out is None and cfg.out is None) or (
        out is not None and cfg.out is not None and Path(out).resolve() == Path(cfg.out).resolve()
    )
    if not same:
        raise RunExistsError(
            f"run {d} already exists and collected {out or 'its own RUN_DIR/dataset'}; choose another --name "
            f"(the same command with --out {out or d / 'dataset'} resumes it)"
        )
    return True


def _precheck(cfg: CollectConfig, sim: SimConfig, seed: int, out: Path | None) -> None:
    """Every check collect_dataset makes before collecting, without writing anything."""
    sim = collection_sim(sim, cfg)
    if sim.backend == "ai2thor":  # a missing build or display: one line now, before a run or a manifest exists
        check_requirements(sim, resolve_build(sim))
    scenes = resolve_scenes(cfg.scenes)
    plan, split = make_plan(cfg, sim, seed, scenes), make_split(cfg, scenes)
    if out is None:
        return
    folder_target(out, "--out")  # a file, or a path under one: one line now, not a NotADirectoryError later
    if not out.exists():
        return
    if (out / ds.MANIFEST).is_file():
        manifest = ds.read_manifest(out)
        if plan_differences(manifest["plan"], plan) or manifest.get("split") != split:
            open_dataset(out, plan, split)  # raises, naming what differs
    elif is_foreign(out):
        raise DataError(f"{out} exists and is not a colman dataset; choose an empty or new --out folder")


def verify_command(root: str | os.PathLike[str], log: Callable[[str], None] = print) -> ds.VerifyReport:
    """``colman collect --verify DIR``: check every shard; print problems and notes; DataError if corrupted."""
    if not Path(root).is_dir():
        what = "is a file, not a folder" if Path(root).exists() else "does not exist"
        raise DataError(f"dataset folder {root} {what}; pass --verify with a folder written by colman collect")
    rep = ds.verify_dataset(root)
    for p in rep.problems:
        log(f"problem: {p}")
    for n in rep.notes:
        log(f"note: {n}")
    if not rep.ok:
        raise DataError(
            f"dataset {root} is corrupted: {len(rep.problems)} bad shard(s) of "
            f"{rep.shards + len(rep.problems)}, first: {rep.problems[0]}"
        )
    log(
        f"{root}: ok, {rep.shards} shards, {rep.frames} frames, checksums match ({'complete' if rep.complete else 'unfinished'})"
    )
    return rep
