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
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from colman.classes import CLASSES
from colman.config.collect import CollectConfig
from colman.config.sim import SimConfig
from colman.data import dataset as ds
from colman.data.plan import collect_shard, plan_scene
from colman.data.splits import DEFAULT_RATIOS, scene_split
from colman.errors import BackendError, ColmanError, ConfigError, DataError

Emit = Callable[[tuple[Any, ...]], None]
LOCK = ".collect.lock"


def is_foreign(out: Path) -> bool:
    """Whether folder ``out`` holds anything but what a collection killed before its first manifest leaves (the
    lock file, a half-written manifest's temporary file): then it is not ours to fill."""
    return any(p.name != LOCK and not _manifest_temp(p) for p in out.iterdir())


def _manifest_temp(p: Path) -> bool:
    return p.name.startswith(f".{ds.MANIFEST}.") and p.name.endswith(".tmp") and p.is_file()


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


def collection_sim(sim: SimConfig, cfg: CollectConfig) -> SimConfig:
    """The simulator settings collection runs with: frame size and turn angle come from the collect options."""
    if sim.agents < 2:
        raise ConfigError("collection needs two agents (one moves, one stays); pass --agents 2")
    return sim.replace(size=cfg.frame_size, rotate_step=360 // cfg.turns)


def make_plan(cfg: CollectConfig, sim: SimConfig, seed: int, scenes: list[str]) -> dict[str, Any]:
    """Everything that decides the frames' content; a resumed collection must match it exactly."""
    return {
        "scenes": scenes,
        "seed": seed,
        "positions_per_scene": cfg.positions_per_scene,
        "shard_positions": cfg.shard_positions,
        "turns": cfg.turns,
        "size": cfg.frame_size,
        "image_format": cfg.image_format,
        "backend": sim.backend,
        "sim": {k: getattr(sim, k) for k in _PLAN_SIM_FIELDS + _PLAN_SIM_BACKEND.get(sim.backend, ())},
    }


#: The simulator settings that change what a frame shows or how it is labelled (a resume must match them).
_PLAN_SIM_FIELDS = ("agents", "grid_size", "rotate_step", "horizon", "fov", "visibility_distance", "visible_agents")
_PLAN_SIM_BACKEND = {"ai2thor": ("thor_render_size", "thor_quality")}
#: Values of plan settings that manifests written before they were recorded were collected with.
_PLAN_SIM_DEFAULTS = {"visible_agents": True, "thor_render_size": 300, "thor_quality": "Very Low"}


def plan_differences(stored: dict[str, Any], plan: dict[str, Any]) -> list[str]:
    """The plan keys in which a dataset's stored plan differs from this command's (empty: it can be resumed)."""
    stored = dict(stored)
    if isinstance(stored.get("sim"), dict) and isinstance(plan.get("sim"), dict):
        sim = dict(stored["sim"])
        for k in plan["sim"]:
            if k not in sim and k in _PLAN_SIM_DEFAULTS:
                sim[k] = _PLAN_SIM_DEFAULTS[k]
        stored["sim"] = sim
    # every scene is planned on its own: the order of --scenes only decides which is collected first
    if isinstance(stored.get("scenes"), list) and isinstance(plan.get("scenes"), list):
        if sorted(stored["scenes"]) == sorted(plan["scenes"]):
            stored["scenes"] = plan["scenes"]
    return sorted(k for k in set(plan) | set(stored) if plan.get(k) != stored.get(k))


def make_split(cfg: CollectConfig, scenes: list[str]) -> dict[str, Any]:
    spec: dict[str, Any] = {"by": cfg.split_by, "seed": cfg.split_seed, "ratios": list(DEFAULT_RATIOS)}
    if cfg.split_by == "scene":
        spec["scenes"] = scene_split(scenes, cfg.split_seed)
    else:
        spec["leakage"] = (
            "split by image: frames of one position and of neighbouring positions are near-duplicates, so val/test "
            "frames have near-copies in train; scores measure memorisation, not generalisation to new rooms"
        )
    return spec


def open_dataset(out: Path, plan: dict[str, Any], split: dict[str, Any]) -> dict[str, Any]:
    """The manifest to continue: a new one, or the existing one when its plan matches (resume)."""
    if (out / ds.MANIFEST).is_file():
        manifest = ds.read_manifest(out)
        diff = plan_differences(manifest["plan"], plan)
        if manifest.get("split") != split:
            diff.append("split")
        if diff:
            raise DataError(
                f"{out} was collected with other settings ({', '.join(diff)} differ); pass the same options to resume "
                "it, or choose another --out"
            )
        return manifest
    if out.exists() and is_foreign(out):
        raise DataError(f"{out} exists and is not a colman dataset; choose an empty or new --out folder")
    manifest = {
        "format": ds.FORMAT,
        "version": ds.VERSION,
        "classes": list(CLASSES),
        "image": {
            "height": plan["size"],
            "width": plan["size"],
            "channels": 3,
            "dtype": "uint8",
            "encoding": plan["image_format"],
        },
        "plan": plan,
        "split": split,
        "scenes": {},
        "shards": [],
        "complete": False,
    }
    ds.write_manifest(out, manifest)
    return manifest


def adopt_finished(out: Path, manifest: dict[str, Any]) -> int:
    """Add shards whose files were finished after the manifest was last written (checked, never rewritten)."""
    known = {e["name"] for e in manifest["shards"]}
    adopted = 0
    for tmp in out.iterdir():  # a manifest write killed half-way (kill -9); the manifest itself is intact
        if _manifest_temp(tmp):
            tmp.unlink(missing_ok=True)
    shards_dir = out / ds.SHARDS
    if not shards_dir.is_dir():
        return 0
    for tmp in shards_dir.glob(".*.tmp"):  # left by a writer killed mid-write (we hold the folder's lock)
        tmp.unlink(missing_ok=True)
    for meta in sorted(shards_dir.glob("*.json")):
        name = meta.name[: -len(".json")]
        if name in known:
            continue
        entry = ds.adopt_shard(out, name)
        if entry is not None and entry["scene"] in manifest["plan"]["scenes"]:
            manifest["shards"].append(entry)
            adopted += 1
    return adopted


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
    from colman.sim import make_backend

    return make_backend(sim)


def _worker(sim_dict: dict[str, Any], plan: dict[str, Any], out: str, tasks: Any, results: Any) -> None:
    """Worker process: one backend, whole scenes from ``tasks`` until the None sentinel."""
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
            ctx.Process(target=_worker, args=(sim.to_dict(), plan, str(out), tasks, results), daemon=True)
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
    import colman.errors as errors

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
    from colman.tasks.scenes import resolve_scenes

    t0 = time.monotonic()
    out = Path(out)
    sim = collection_sim(sim, cfg)
    scenes = resolve_scenes(cfg.scenes)
    plan, split = make_plan(cfg, sim, seed, scenes), make_split(cfg, scenes)
    if out.exists() and not out.is_dir():
        raise DataError(f"{out} is a file, not a folder; pass --out with a new or dataset folder")
    if out.is_dir() and not (out / ds.MANIFEST).is_file() and is_foreign(out):
        raise DataError(f"{out} exists and is not a colman dataset; choose an empty or new --out folder")
    with _locked(out):
        return _collect(cfg, sim, plan, split, scenes, out, on_event, log, t0)


@contextlib.contextmanager
def _locked(out: Path) -> Any:
    """One collection per dataset folder at a time (two would write the same shards)."""
    import fcntl

    if out.exists() and not out.is_dir():
        raise DataError(f"{out} is a file; pass --out with a folder")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOCK, "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise DataError(f"{out} is being collected by another colman collect; wait for it or stop it") from None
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
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
    from rich.text import Text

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
