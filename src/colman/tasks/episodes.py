"""FurnLift episodes as data: what is needed to replay one exactly, and the JSON file format of fixed sets.

An :class:`EpisodeSpec` names the scene, the scene type, the target class (``target``, written only when it is not
Television), the target's placement (``tv``; dynamic scenes: where ``CreateObjectOnFloor`` put it; static scenes:
nothing, the scene's own object stays) and both agents' start poses.
Goal poses follow from the scene and the TV; a fixed episode caches them (``goals`` below).

Episode file (``colman-furnlift-episodes``, version 1); the cache holds one per scene and scene type, a file given
with ``--episodes-file`` (or the ``episodes.json`` a ``colman eval`` run writes) may hold several scenes::

    {"format": "colman-furnlift-episodes", "version": 1,
     "key": {...what the episodes depend on: backend, scene type, grid, visibility, horizon, ...},
     "scene_digests": {"FloorPlan226": "sha1 of the scene's reachable cells and objects at reset", ...},
     "episodes": [{"scene": "FloorPlan226", "scene_type": "dynamic", "index": 0, "seed": [...],
                   "tv": {"position": {"x": .., "y": .., "z": ..}, "rotation": {"x": .., "y": .., "z": ..}},
                   "agents": [{"x": .., "y": .., "z": .., "rotation": 90, "horizon": 0.0}, {...}],
                   "initial_manhattan_steps": 12.5, "optimal_joint_steps": 14,
                   "goals": [[x, z, rotation], ...]}, ...]}

``initial_manhattan_steps`` and ``optimal_joint_steps`` are informational (difficulty bin and the expert's optimum
when the file was written). ``goals`` caches the poses from which the TV is visible: they follow from the scene and
the TV (before the agents are placed), and replaying with them skips ``GetPositionsObjectVisibleFrom``, the costliest
call of an episode's set-up; without them the backend is asked.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from colman.classes import DEFAULT_TARGET, LIFTABLE
from colman.errors import ConfigError, DataError
from colman.scenes import resolve_scenes
from colman.tracking.atomic import atomic_write_json

FORMAT = "colman-furnlift-episodes"
VERSION = 1


@dataclass(frozen=True)
class EpisodeSpec:
    scene: str
    scene_type: str  # "static" | "dynamic"
    agents: tuple[dict[str, float], ...]  # start poses {"x", "y", "z", "rotation", "horizon"}
    tv: dict[str, dict[str, float]] | None = None  # dynamic: {"position": {...}, "rotation": {...}}
    index: int = -1  # position in a fixed set (-1: sampled for training)
    seed: tuple[int, ...] = ()  # the seed the episode was drawn with
    extra: dict[str, Any] = field(default_factory=dict, compare=False)  # informational fields
    target: str = DEFAULT_TARGET  # the class to lift; "tv" above is where its object was placed

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if self.target == DEFAULT_TARGET:  # the paper's task: files stay as they were before targets existed
            del d["target"]
        d["agents"] = [dict(a) for a in self.agents]
        d["seed"] = list(self.seed)
        extra = d.pop("extra")
        d.update(extra)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EpisodeSpec:
        try:
            known = {"scene", "scene_type", "agents", "tv", "index", "seed", "target"}
            target = str(d.get("target", DEFAULT_TARGET))
            if target not in LIFTABLE:
                raise ValueError(f"target {target!r} is not a liftable class")
            agents = tuple({k: float(v) for k, v in a.items()} for a in d["agents"])
            if d["scene_type"] not in ("static", "dynamic"):
                raise ValueError(f"scene type {d['scene_type']!r}")
            if len(agents) != 2:
                raise ValueError(f"{len(agents)} start poses, FurnLift has 2 agents")
            for a in agents:
                _ = a["x"], a["y"], a["z"], a["rotation"]  # what the replay teleports the agents to
            try:
                resolve_scenes([str(d["scene"])])
            except ConfigError:
                raise ValueError(f"scene {d['scene']!r} is not a FurnLift living room") from None
            goals = d.get("goals")
            if goals is not None and not (
                isinstance(goals, list) and all(isinstance(g, list | tuple) and len(g) == 3 for g in goals)
            ):
                raise ValueError("goals must be a list of [x, z, rotation]")
            for g in goals or ():
                _ = [float(v) for v in g]
            tv = d.get("tv")
            if tv is not None:
                tv = {k: {c: float(x) for c, x in tv[k].items()} for k in ("position", "rotation")}
            return cls(
                scene=str(d["scene"]),
                scene_type=str(d["scene_type"]),
                agents=agents,
                tv=tv,
                index=int(d.get("index", -1)),
                seed=tuple(int(s) for s in d.get("seed", ())),
                extra={k: v for k, v in d.items() if k not in known},
                target=target,
            )
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise DataError(
                f"episode entry is malformed ({type(e).__name__}: {e}); regenerate the episode file"
            ) from None


def key_digest(key: Mapping[str, Any]) -> str:
    return hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]


def write_episode_file(
    path: str | Path, key: Mapping[str, Any], scene_digests: Mapping[str, str], episodes: Sequence[EpisodeSpec]
) -> None:
    atomic_write_json(
        path,
        {
            "format": FORMAT,
            "version": VERSION,
            "key": dict(key),
            "scene_digests": dict(scene_digests),
            "episodes": [e.to_dict() for e in episodes],
        },
    )


def read_episode_file(path: str | Path) -> dict[str, Any]:
    """The parsed file: {"key", "scene_digests", "episodes": [EpisodeSpec]}; DataError when it is not one."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"episode file {p} does not exist; check the path or leave --episodes-file out to generate one")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"episode file {p} is not valid JSON ({e}); regenerate it") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise DataError(f"{p} is not a colman episode file (format {FORMAT!r}); give a file written by colman")
    if data.get("version") != VERSION:
        raise DataError(
            f"episode file {p} has version {data.get('version')!r}, this colman reads {VERSION}; regenerate it"
        )
    episodes = data.get("episodes")
    if not isinstance(episodes, list):
        raise DataError(f"episode file {p} has no episode list; regenerate it")
    specs = []
    for k, e in enumerate(episodes):
        try:
            specs.append(EpisodeSpec.from_dict(e))
        except DataError as err:
            raise DataError(f"{p}, entry {k}: {err}") from None
    return {"key": data.get("key", {}), "scene_digests": dict(data.get("scene_digests") or {}), "episodes": specs}
