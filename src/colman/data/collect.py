"""``colman collect``: the collection loop, parallel over scenes, resumable, with a manifest kept up to date.

Flow: resolve scenes -> open (or resume) the dataset folder -> adopt shards finished after the manifest was last
written -> workers (one backend each) take whole scenes, plan them (:mod:`colman.data.plan`), collect and write
every shard not yet done, and report each finished shard -> this process records it in the manifest and drives
the progress bar. ``serial`` runs the same scene function in this process.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
from rich.text import Text

import colman.errors as errors
from colman.config.collect import CollectConfig
from colman.config.sim import SimConfig
from colman.data import dataset as ds
from colman.data.plan import collect_shard, plan_scene
from colman.data.resume import LOCK, adopt_finished, collection_sim, is_foreign, make_plan, make_split, open_dataset
from colman.errors import BackendError, ColmanError, DataError
from colman.processes import die_with_parent
from colman.scenes import resolve_scenes
from colman.sim import make_backend
from colman.threads import pin_role
from colman.tracking.lock import hold

Emit = Callable[[tuple[Any, ...]], None]


@dataclass
class CollectResult:
    out: Path
    frames_total: int  # frames in the dataset now
    frames_new: int  # frames collected by this call
    shards_new: int
    seconds: float
    complete: bool

    @property
    def frames_per_s(self) -> float:
        return self.frames_new / self.seconds if self.seconds > 0 else 0.0


# ---- the per-scene job (run by a worker process, or in-process when serial) --------------------------------------
def collect_scene(backend: Any, scene: str, done: set[int], plan: dict[str, Any], out: Path, emit: Emit) -> None:
    backend.reset(scene)
    reachable = backend.step(action="GetReachablePositions").metadata.get("actionReturn") or []
    shards = plan_scene(
        scene,
        reachable,
        seed=plan["seed"],
        positions=plan["positions_per_scene"],
        shard_positions=plan["shard_positions"],
    )
    turns = plan["turns"]
    emit(
        (
            "plan",
            scene,
            {"shards": len(shards), "positions": sum(len(s.positions) for s in shards), "reachable": len(reachable)},
        )
    )
    pending = [s for s in shards if s.index not in done]
    emit(("pending", scene, sum(len(s.positions) for s in pending) * turns))
    for sp in pending:
        frames, metas, extra = collect_shard(
            backend, sp, turns=turns, size=plan["size"], horizon=float(plan["sim"]["horizon"]),
            tick=lambda n: emit(("frames", n, turns)),
        )  # fmt: skip
        entry = ds.write_shard(out, scene, sp.index, frames, metas, encoding=plan["image_format"], extra=extra)
        emit(("shard", entry))


def _make_backend(sim: SimConfig) -> Any:
    return make_backend(sim)


def _worker(sim_dict: dict[str, Any], plan: dict[str, Any], out: str, tasks: Any, results: Any, parent: int) -> None:
    """Worker process: one backend, whole scenes from ``tasks`` until the None sentinel; dies with ``parent``."""
    die_with_parent(parent)
    pin_role("collect")
    backend = None
    try:
        backend = _make_backend(SimConfig.from_dict(sim_dict))
        while (task := tasks.get()) is not None:
            scene, done = task
            collect_scene(backend, scene, set(done), plan, Path(out), results.put)
        results.put(("exit",))
    except BaseException as e:  # report, then exit: the parent decides
        kind = type(e).__name__ if isinstance(e, ColmanError) else "internal"
        results.put(
            ("error", kind, f"{type(e).__name__}: {e}" if kind == "internal" else str(e), traceback.format_exc())
        )
    finally:
        if backend is not None:
            with contextlib.suppress(Exception):
                backend.stop()


class _Recorder:
    """The parent's side: manifest updates (throttled, always on exit), progress, counters."""

    def __init__(self, out: Path, manifest: dict[str, Any], progress: Any, on_event: Emit | None) -> None:
        self.out, self.manifest, self.progress, self.on_event = out, manifest, progress, on_event
        self.frames_new = self.shards_new = 0
        self._last_write = 0.0
        self.task = progress.add_task("collecting", total=None) if progress is not None else None
        self._pending = 0

    def __call__(self, msg: tuple[Any, ...]) -> None:
        kind = msg[0]
        if kind == "plan":
            self.manifest["scenes"][msg[1]] = msg[2]
        elif kind == "pending":
            self._pending += msg[2]
            if self.progress is not None:
                self.progress.update(self.task, total=self._pending)
        elif kind == "frames":
            self.frames_new += msg[1]
            if self.progress is not None:
                self.progress.update(self.task, advance=msg[1] if msg[1] else msg[2])
        elif kind == "shard":
            self.manifest["shards"].append(msg[1])
            self.shards_new += 1
            if time.monotonic() - self._last_write > 2.0:
                self.flush()
        if self.on_event is not None:
            self.on_event(msg)

    def flush(self) -> None:
        ds.write_manifest(self.out, self.manifest)
        self._last_write = time.monotonic()


def _n_workers(cfg: CollectConfig, n_scenes: int) -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cfg.workers or cores, n_scenes))


def _run_parallel(
    sim: SimConfig, plan: dict[str, Any], out: Path, jobs: list[tuple[str, list[int]]], n: int, rec: _Recorder
) -> None:
    ctx = mp.get_context("spawn")  # no fork: the parent may hold threads (CodeCarbon, TensorBoard)
    tasks, results = ctx.Queue(), ctx.Queue()
    for job in jobs:
        tasks.put(job)
    for _ in range(n):
        tasks.put(None)
    old = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"  # one core per worker
    try:
        procs = [
            ctx.Process(target=_worker, args=(sim.to_dict(), plan, str(out), tasks, results, os.getpid()), daemon=True)
            for _ in range(n)
        ]
        for p in procs:
            p.start()
    finally:
        if old is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = old
    alive = n
    try:
        while alive:
            try:
                msg = results.get(timeout=1.0)
            except queue.Empty:
                if not any(p.is_alive() for p in procs) and results.empty():
                    raise BackendError(
                        "a collection worker died without a word (out of memory?); resume with the same --out"
                    ) from None
                continue
            if msg[0] == "exit":
                alive -= 1
            elif msg[0] == "error":
                _raise_worker_error(msg)
            else:
                rec(msg)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=10)


def _raise_worker_error(msg: tuple[Any, ...]) -> None:
    _, kind, text, tb = msg
    if kind == "internal":
        if os.environ.get("COLMAN_DEBUG"):
            print(tb)
        raise RuntimeError(f"collection worker failed: {text}")
    raise getattr(errors, kind, ColmanError)(text)


def collect_dataset(
    cfg: CollectConfig,
    sim: SimConfig,
    *,
    seed: int,
    out: str | os.PathLike[str],
    on_event: Emit | None = None,
    log: Callable[[str], None] = print,
) -> CollectResult:
    """Collect (or resume) the dataset in ``out``; returns what was done. on_event sees every worker message."""
    pin_role("collect")  # this process (the serial mode) and the workers it starts
    t0 = time.monotonic()
    out = Path(out)
    sim = collection_sim(sim, cfg)
    scenes = resolve_scenes(cfg.scenes)
    plan, split = make_plan(cfg, sim, seed, scenes), make_split(cfg, scenes)
    if out.exists() and not out.is_dir():
        raise DataError(f"{out} is a file, not a folder; pass --out with a new or dataset folder")
    if out.is_dir() and not (out / ds.MANIFEST).is_file() and is_foreign(out):
        raise DataError(f"{out} exists and is not a colman dataset; choose an empty or new --out folder")
    fresh = not out.exists()
    try:
        with _locked(out):
            return _collect(cfg, sim, plan, split, scenes, out, on_event, log, t0)
    except Exception:  # not an interrupt: what a Ctrl-C leaves is kept, as the CLI says
        if fresh:
            _discard_if_empty(out)
        raise


def _discard_if_empty(out: Path) -> None:
    """Remove a dataset folder this call created when the collection failed before any shard was written.

    A backend that cannot start (an AI2-THOR build that crashes, a worker that dies at once) would otherwise leave a
    manifest of nothing, which a later collection into the same --out with other settings is refused by.
    """
    keep = {ds.MANIFEST, LOCK}
    for p in out.rglob("*"):
        if p.is_file() and p.name not in keep and not p.name.endswith(".tmp"):
            return  # a shard (or something else) was written: keep it all
    shutil.rmtree(out, ignore_errors=True)


@contextlib.contextmanager
def _locked(out: Path) -> Any:
    """One collection per dataset folder at a time (two would write the same shards)."""
    if out.exists() and not out.is_dir():
        raise DataError(f"{out} is a file; pass --out with a folder")
    out.mkdir(parents=True, exist_ok=True)
    with hold(out / LOCK, subject=f"{out} is being collected by another colman collect", fix="wait for it or stop it"):
        yield


def _collect(
    cfg: CollectConfig,
    sim: SimConfig,
    plan: dict[str, Any],
    split: dict[str, Any],
    scenes: list[str],
    out: Path,
    on_event: Emit | None,
    log: Callable[[str], None],
    t0: float,
) -> CollectResult:
    manifest = open_dataset(out, plan, split)
    adopted = adopt_finished(out, manifest)
    if adopted:
        log(f"adopted {adopted} shard(s) finished after the manifest was last written")
    done: dict[str, list[int]] = {s: [] for s in scenes}
    for e in manifest["shards"]:
        done[e["scene"]].append(int(e["index"]))
    jobs = [
        (s, sorted(done[s]))
        for s in scenes
        if s not in manifest["scenes"] or len(done[s]) < manifest["scenes"][s]["shards"]
    ]
    if not jobs:
        manifest["complete"] = True
        ds.write_manifest(out, manifest)
        return CollectResult(out, manifest["counts"]["frames"], 0, 0, time.monotonic() - t0, True)
    progress = _progress(cfg)
    rec = _Recorder(out, manifest, progress, on_event)
    t_collect = time.monotonic()
    try:
        with progress if progress is not None else contextlib.nullcontext():
            if cfg.serial:
                backend = _make_backend(sim)
                try:
                    for scene, d in jobs:
                        collect_scene(backend, scene, set(d), plan, out, rec)
                finally:
                    backend.stop()
            else:
                _run_parallel(sim, plan, out, jobs, _n_workers(cfg, len(jobs)), rec)
        planned = {s: v["shards"] for s, v in manifest["scenes"].items()}
        have: dict[str, int] = {}
        for e in manifest["shards"]:
            have[e["scene"]] = have.get(e["scene"], 0) + 1
        manifest["complete"] = all(have.get(s, 0) == planned.get(s, -1) for s in scenes)
    finally:
        rec.flush()
    seconds = time.monotonic() - t_collect
    return CollectResult(
        out, manifest["counts"]["frames"], rec.frames_new, rec.shards_new, seconds, manifest["complete"]
    )


def _progress(cfg: CollectConfig) -> Any:
    if not cfg.progress:
        return None

    class FramesPerSecond(ProgressColumn):
        def render(self, task: Any) -> Text:
            return Text(f"{task.speed or 0:6.0f} frames/s")

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        FramesPerSecond(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
    )
