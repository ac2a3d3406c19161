"""What a collection is, and whether a dataset folder may be resumed: the plan, the split, the manifest.

A dataset's manifest stores its plan (everything that decides the frames' content: scenes, seed, positions,
shards, turns, size, image format, backend and the simulator settings that change a frame or its labels) and
its split. ``colman collect`` into an existing folder continues it only when this command's plan and split are
the same (:func:`open_dataset`); shards finished after the manifest was last written are adopted
(:func:`adopt_finished`). The collection loop itself is :mod:`colman.data.collect`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from colman.classes import CLASSES
from colman.config.collect import CollectConfig
from colman.config.sim import SimConfig
from colman.data import dataset as ds
from colman.data.splits import DEFAULT_RATIOS, scene_split
from colman.errors import ConfigError, DataError

LOCK = ".collect.lock"


def is_foreign(out: Path) -> bool:
    """Whether folder ``out`` holds anything but what a collection killed before its first manifest leaves (the
    lock file, a half-written manifest's temporary file): then it is not ours to fill."""
    return any(p.name != LOCK and not _manifest_temp(p) for p in out.iterdir())


def _manifest_temp(p: Path) -> bool:
    return p.name.startswith(f".{ds.MANIFEST}.") and p.name.endswith(".tmp") and p.is_file()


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
