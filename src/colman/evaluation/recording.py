"""Episode recordings for ``colman eval --record N`` / ``--record-failures``: watch what the agents do.

The evaluator hands each episode's steps to an observer (:class:`EpisodeRecorder`): ``begin`` after the reset,
``step`` after every joint step, ``end`` with the episode's metric record. The recorder only *reads* the state
(both agents' frames and poses from the last event, the TV, the expert's current goal pose pair): it never steps
the simulator, so a recorded episode takes the same actions and gets the same metrics as an unrecorded one.

What is kept per step is small (two policy-sized frames, poses, actions, rewards); frames are drawn and encoded
when the episode ends (:mod:`colman.evaluation.recording_media`), and only for the episodes to keep: the first N
of the episode list, or with ``--record-failures`` the first N that failed (10 when N is not given).

Files go to ``<run>/recordings/<scene>-<scene type>-<index>.gif`` (or ``.mp4``), with ``index.json`` listing them
with their episode's metrics. Episodes of one list that share that name (an ``--episodes-file`` whose episodes have
no index, or repeat one) are named by their position in the list instead, ``<scene>-<scene type>-ep<position>``,
so that no recording replaces another. With ``--workers`` > 1 each worker process records its own episodes and
:meth:`EpisodeRecorder.finish` (in the parent) keeps the first N failures in episode order.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from colman.config.record import RecordConfig
from colman.evaluation.recording_media import FrameComposer, StepState, mp4_encoder, resolve_format, write_animation
from colman.evaluation.topdown import RoomMap, map_from_metadata, map_from_scene
from colman.sim.rooms import room_geometry
from colman.tracking.atomic import atomic_write_json

ROTATIONS = (0.0, 90.0, 180.0, 270.0)


def episode_key(scene: str, scene_type: str, index: int) -> str:
    """The file stem of an episode's recording."""
    return f"{scene}-{scene_type}-{index:03d}" if index >= 0 else f"{scene}-{scene_type}"


def episode_stems(episodes: Sequence[Any]) -> list[str]:
    """The file stem of each episode of an evaluation list, unique within it: :func:`episode_key`, or where two
    episodes share that key, ``<scene>-<scene type>-ep<position in the list>``."""
    keys = [episode_key(e.scene, e.scene_type, e.index) for e in episodes]
    counts: dict[str, int] = {}
    for k in keys:
        counts[k] = counts.get(k, 0) + 1
    return [k if counts[k] == 1 else f"{e.scene}-{e.scene_type}-ep{pos:04d}"
            for pos, (k, e) in enumerate(zip(keys, episodes, strict=True))]  # fmt: skip


def _signature(spec: Any) -> str:
    """What tells an episode of the list apart (the fields a replay uses), the same in a worker process."""
    d = spec.to_dict()
    return json.dumps({k: d.get(k) for k in ("scene", "scene_type", "index", "seed", "agents", "tv")},
                      sort_keys=True, default=str)  # fmt: skip


# ---- reading the state (never stepping) --------------------------------------------------------------------------
def _grid_origin(task: Any) -> np.ndarray:
    """World x, z of grid cell (0, 0), from agent 0's position and cell."""
    cell = np.asarray(task.graph.cell_of(task.agent_node(0)), dtype=float)
    return np.asarray(task.agent_xz(0), dtype=float) - cell * task.grid


def room_map(env: Any) -> RoomMap:
    """The map of the episode's room as the backend has it now (objects from the last event's metadata)."""
    task = env.task
    objects = task.backend.last_event.events[0].metadata["objects"]
    cells = np.asarray(task.graph.cells, dtype=float).reshape(-1, 2) * task.grid + _grid_origin(task)
    geometry = room_geometry(env.sim.backend, task.spec.scene)
    if geometry is not None:
        return map_from_scene(geometry, objects, cells, grid=task.grid, tv_id=task.tv_id)
    return map_from_metadata(objects, cells, task.grid, name=task.spec.scene, tv_id=task.tv_id)


def _poses(task: Any) -> tuple[tuple[float, float, float], ...]:
    out = []
    for i in range(task.n_agents):
        a = task.backend.last_event.events[i].metadata["agent"]
        out.append((float(a["position"]["x"]), float(a["position"]["z"]), float(a["rotation"]["y"]) % 360.0))
    return tuple(out)


def _goals(task: Any, origin: np.ndarray) -> tuple[tuple[float, float, float], ...] | None:
    """The goal pose pair the expert heads for from where the agents stand now (None when there is none)."""
    pair = task.expert.best_pair([task.agent_node(i) for i in range(task.n_agents)])
    if pair is None:
        return None
    out = []
    for node in pair:
        cx, cz = task.graph.cell_of(node)
        out.append((float(origin[0] + cx * task.grid), float(origin[1] + cz * task.grid), ROTATIONS[node % 4]))
    return tuple(out)


def capture(env: Any, step: int, origin: np.ndarray, infos: Mapping[str, Any],
            actions: Sequence[str] | None = None, rewards: Sequence[float] | None = None) -> StepState:  # fmt: skip
    """The state after ``step`` joint steps, read from the task and the last event."""
    task = env.task
    views = tuple(np.array(f, copy=True) for f in task.frames())
    return StepState(
        step=step,
        views=views,
        poses=_poses(task),
        goals=_goals(task, origin),
        actions=tuple(actions) if actions is not None else None,
        rewards=tuple(float(r) for r in rewards) if rewards is not None else None,
        tv_visible=tuple(bool(infos[a]["tv_visible"]) for a in env.possible_agents),
        lifted=bool(task.counters.lifted),
        target=task.target,
    )


# ---- the observer -----------------------------------------------------------------------------------------------
class EpisodeRecorder:
    """Observer of evaluation episodes that saves the chosen ones as animations (see the module docstring).

    ``selected``: file stems of the episodes to record (the first N), or None to record failures (up to
    ``limit`` per process). ``episodes``: the evaluation list, which names each episode's file
    (:func:`episode_stems`); without it a file is named by :func:`episode_key`. Picklable before use, so
    evaluation worker processes get their own copy.
    """

    def __init__(self, cfg: RecordConfig, out_dir: str | Path, selected: frozenset[str] | None, fmt: str,
                 encoder: str | None = None, episodes: Sequence[Any] | None = None) -> None:  # fmt: skip
        self.cfg, self.out_dir, self.selected = cfg, Path(out_dir), selected
        self.fmt, self.encoder = fmt, encoder
        self.written: list[Path] = []
        self._states: list[StepState] | None = None
        self.stems: list[str] | None = None
        self._by_signature: dict[str, list[str]] = {}
        if episodes is not None:
            self.stems = episode_stems(episodes)
            for e, stem in zip(episodes, self.stems, strict=True):
                self._by_signature.setdefault(_signature(e), []).append(stem)
        self._begun: set[str] = set()
        # index.json is kept up to date after each recording by the process that made the recorder (the serial
        # mode), so that an interrupted evaluation still says which episode each file shows; worker processes leave
        # it to finish() in the parent.
        self._pid = os.getpid()
        self._so_far: list[dict[str, Any]] = []

    def stem_of(self, spec: Any) -> str:
        """The file stem of ``spec``'s recording. An episode listed twice exactly alike takes the next stem this
        process has not used; over worker processes both copies may take the first (one file for the two)."""
        found = self._by_signature.get(_signature(spec)) if self._by_signature else None
        if not found:
            return episode_key(spec.scene, spec.scene_type, spec.index)
        return next((s for s in found if s not in self._begun), found[0])

    def _wanted(self, stem: str) -> bool:
        if self.selected is not None:
            return stem in self.selected
        return len(self.written) < self.cfg.limit

    def begin(self, env: Any, spec: Any, infos: Mapping[str, Any]) -> None:
        self._stem = self.stem_of(spec)
        self._states = None
        self._begun.add(self._stem)
        if not self._wanted(self._stem):
            return
        self._room = room_map(env)
        self._title = f"{self._room.name} #{spec.index:03d}" if spec.index >= 0 else self._room.name
        self._origin = _grid_origin(env.task)
        self._max_steps = env.task.task.max_agent_steps // env.task.n_agents
        self._states = [capture(env, 0, self._origin, infos)]

    def step(self, env: Any, actions: Mapping[str, int], rewards: Mapping[str, float],
             infos: Mapping[str, Any]) -> None:  # fmt: skip
        if self._states is None:
            return
        names = [env.action_names[int(actions[a])] for a in env.possible_agents]
        r = [rewards[a] for a in env.possible_agents]
        self._states.append(capture(env, len(self._states), self._origin, infos, names, r))

    def end(self, env: Any, record: Mapping[str, Any]) -> Path | None:
        states, self._states = self._states, None
        if states is None or (self.selected is None and record.get("success", 0.0) >= 1.0):
            return None
        path = self.write(states, self._room, self._stem, self._title, self._max_steps)
        self.written.append(path)
        if os.getpid() == self._pid:
            self._so_far.append(self._entry(path, record))
            self._write_index(self._so_far)
        return path

    def _entry(self, path: Path, r: Mapping[str, Any]) -> dict[str, Any]:
        return {"file": path.name, "scene": r["scene"], "scene_type": r["scene_type"], "index": r["index"],
                "frames": int(r["ep_length"]) // 2 + 1, "success": r.get("success"), "md_spl": r.get("md_spl"),
                "ep_length": r.get("ep_length"), "reward": r.get("reward"),
                "target": r.get("target", "Television")}  # fmt: skip

    def _write_index(self, entries: list[dict[str, Any]]) -> None:
        atomic_write_json(self.out_dir / "index.json", {"format": self.fmt, "size": self.cfg.size,
                                                        "fps": self.cfg.fps, "recordings": entries})  # fmt: skip

    def write(self, states: Sequence[StepState], room: RoomMap, stem: str, title: str,
              max_steps: int | None = None) -> Path:  # fmt: skip
        comp = FrameComposer(
            room, self.cfg.size, title=title, max_steps=max_steps, target=states[0].target if states else "Television"
        )
        return write_animation(self.out_dir / stem, comp.frames(states), self.cfg.fps, self.fmt, self.encoder)

    # ---- in the parent, after the evaluation ----------------------------------------------------------------
    def finish(self, records: Sequence[Mapping[str, Any]], console: Any = None) -> list[dict[str, Any]]:
        """Keep the recordings that belong (first N failures in episode order), write ``index.json``."""
        failed_kept = 0
        entries = []
        by_position = self.stems is not None and len(self.stems) == len(records)
        for k, r in enumerate(records):
            stem = self.stems[k] if by_position and self.stems else episode_key(r["scene"], r["scene_type"], r["index"])
            path = self.out_dir / f"{stem}.{self.fmt}"
            if not path.is_file():
                continue
            if self.selected is None:
                if r.get("success", 0.0) >= 1.0 or failed_kept >= self.cfg.limit:
                    path.unlink()
                    continue
                failed_kept += 1
            entries.append(self._entry(path, r))
        if entries or self.out_dir.is_dir():
            self._write_index(entries)
        if console is not None:
            what = "failed episodes" if self.selected is None else "episodes"
            console.print(f"recorded {len(entries)} {what} ({self.fmt.upper()}) in {self.out_dir}")
        return entries


def make_recorder(cfg: RecordConfig | None, episodes: Sequence[Any], out_dir: str | Path,
                  console: Any = None) -> EpisodeRecorder | None:  # fmt: skip
    """The recorder ``colman eval`` hands to the evaluator (None when nothing is to be recorded)."""
    if cfg is None or not cfg.enabled:
        return None
    fmt, note = resolve_format(cfg.format)
    if note and console is not None:
        console.print(f"note: {note}")
    episodes = list(episodes)
    selected = None
    if not cfg.failures:
        selected = frozenset(episode_stems(episodes)[: cfg.episodes])
    encoder = None
    if fmt == "mp4":
        encoder = mp4_encoder()
    return EpisodeRecorder(cfg, out_dir, selected, fmt, encoder, episodes=episodes)
