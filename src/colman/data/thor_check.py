"""The first run on a real AI2-THOR build: everything that can only be learnt there, checked in one go.

``scripts/thor_first_run.py`` runs :func:`run_checks` and prints one line per check as it finishes; the JSON
report holds every number. The checks, in order (each starts its own backend where it needs other settings, and
a failed check does not stop the next one):

``start``            start with the given [sim] settings; the build, its scenes, which Cordial Sync actions it has
                     (the others are emulated), the frame and the start-up time
``furnlift-static``  a FurnLift episode in a static scene driven by the expert until the TV is lifted, then the TV's
                     height over a few more steps (does the lifted state hold?)
``furnlift-dynamic`` the same with a TV placed by ``CreateObjectOnFloor`` (the emulated Cordial Sync actions)
``collect``          a small collection with 12 turns of 30 degrees (snapToGrid off), written like ``colman collect``
                     does it: frames, labels, whether the reachable positions lie on the grid
``crash``            Unity killed (SIGKILL) while the backend steps: how long until the error, and its message
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from colman.config import SimConfig, TaskConfig
from colman.config.collect import CollectConfig
from colman.data.collect import collect_scene
from colman.data.resume import collection_sim, make_plan
from colman.errors import BackendError
from colman.sim import thor_emulate
from colman.sim.thor import ThorBackend
from colman.tasks.furnlift import FurnLiftTask

#: Steps after the lift over which the TV's height is watched; a TV that falls shows within a few.
WATCH_STEPS = 5
#: How far (metres) the TV may drop after the lift and still count as held.
HOLD_TOLERANCE_M = 0.05
#: Give up on the crash check after this long without an error (the step timeout is 100 s).
CRASH_LIMIT_S = 120.0


@dataclass
class Check:
    name: str
    ok: bool
    seconds: float
    detail: str
    data: dict[str, Any] = field(default_factory=dict)

    def line(self) -> str:
        return f"check {self.name}: {'ok' if self.ok else 'FAIL'} ({self.seconds:.1f} s) {self.detail}"


def _tv_y(backend: ThorBackend, tv_id: str) -> float | None:
    for o in backend.last_event.events[0].metadata["objects"]:
        if o["objectId"] == tv_id:
            return round(float(o["position"]["y"]), 4)
    return None


def check_start(backend: ThorBackend, seconds: float) -> Check:
    e = backend.last_event
    have = sorted(backend.capabilities)
    lacks = sorted(set(thor_emulate.PROBED_ACTIONS) - backend.capabilities)
    tvs = [o["objectId"] for o in e.metadata["objects"] if o["objectType"] == "Television"]
    data = {
        "build": str(backend.build.executable),
        "platform": backend.build.platform,
        "commit": backend.build.commit,
        "start_seconds": round(seconds, 2),
        "actions_in_build": have,
        "actions_missing": lacks,
        "agents": len(e.events),
        "frame": list(e.events[0].frame.shape),
        "objects": len(e.metadata["objects"]),
        "televisions": tvs,
        "scene": e.metadata.get("sceneName"),
    }
    ok = len(e.events) == backend.cfg.agents and bool(tvs)
    detail = (
        f"{backend.build.platform} build {backend.build.commit or '?'}; of the probed actions it has "
        f"{', '.join(have) or 'none'} and lacks {', '.join(lacks) or 'none'}; {len(e.events)} agents, frames "
        f"{data['frame']}, {len(tvs)} TV(s) in {data['scene']}"
    )
    return Check("start", ok, seconds, detail, data)


def check_furnlift(backend: ThorBackend, sim: SimConfig, scene: str, scene_type: str, seed: int = 0) -> Check:
    t0 = time.monotonic()
    task = FurnLiftTask(backend, sim, TaskConfig(scenes=scene, scene_type=scene_type))
    task.sample(scene, np.random.default_rng(seed))
    before = _tv_y(backend, task.tv_id)
    steps = 0
    while not task.done:
        acts = task.expert_actions()
        if acts is None:
            break
        task.step(acts)
        steps += 1
    lifted = bool(task.counters.lifted)
    after = _tv_y(backend, task.tv_id)
    watched = []
    for _ in range(WATCH_STEPS if lifted else 0):
        backend.step(action="Pass", agentId=0)
        watched.append(_tv_y(backend, task.tv_id))
    held = lifted and after is not None and all(y is not None and y >= after - HOLD_TOLERANCE_M for y in watched)
    data = {"scene": scene, "tv": task.tv_id, "joint_steps": steps, "lifted": lifted, "tv_y_before": before,
            "tv_y_after_lift": after, "tv_y_next_steps": watched, "held": held}  # fmt: skip
    detail = (
        f"{scene}: expert lifted the TV in {steps} joint steps; TV height {before} -> {after} -> {watched} "
        f"over {WATCH_STEPS} more steps ({'held' if held else 'NOT held'})"
        if lifted
        else f"{scene}: the expert did not lift the TV in {steps} joint steps"
    )
    return Check(f"furnlift-{scene_type}", lifted and held, time.monotonic() - t0, detail, data)


def check_collect(sim: SimConfig, scene: str, make: Callable[[SimConfig], ThorBackend], positions: int = 2) -> Check:
    t0 = time.monotonic()
    cfg = CollectConfig(scenes=scene, positions_per_scene=positions, shard_positions=positions, frame_size=sim.size)
    csim = collection_sim(sim, cfg)
    events: list[tuple[Any, ...]] = []
    backend = make(csim)
    try:
        t_start = time.monotonic() - t0
        with tempfile.TemporaryDirectory(prefix="colman-thor-check-") as out:
            collect_scene(backend, scene, set(), make_plan(cfg, csim, 0, [scene]), Path(out), events.append)
        reach = backend.step(action="GetReachablePositions").metadata.get("actionReturn") or []
    finally:
        backend.stop()
    frames = sum(e[1] for e in events if e[0] == "frames")
    shards = [e[1] for e in events if e[0] == "shard"]
    g = csim.grid_size
    off = [p for p in reach if abs(p["x"] / g - round(p["x"] / g)) > 1e-3 or abs(p["z"] / g - round(p["z"] / g)) > 1e-3]
    data = {"rotate_step": csim.rotate_step, "snapToGrid": False, "start_seconds": round(t_start, 2),
            "frames": frames, "shards": len(shards), "reachable": len(reach), "reachable_off_grid": len(off),
            "seconds": round(time.monotonic() - t0, 2)}  # fmt: skip
    ok = frames == positions * cfg.turns and len(shards) == 1
    detail = (
        f"{scene}: {frames} frames ({positions} positions x {cfg.turns} turns of {csim.rotate_step} degrees) in "
        f"{len(shards)} shard; {len(reach)} reachable positions, {len(off)} off the {g:g} m grid"
    )
    return Check("collect", ok, time.monotonic() - t0, detail, data)


def check_crash(backend: ThorBackend, scene: str, kill_after_s: float = 0.5) -> Check:
    """Kill Unity while stepping; the backend must fail with one line naming the exit, long before 100 s."""
    backend.reset(scene)
    proc = backend.unity_process
    killed: dict[str, float] = {}

    def kill() -> None:
        killed["at"] = time.monotonic()
        proc.kill()

    timer = threading.Timer(kill_after_s, kill)
    t0 = time.monotonic()
    timer.start()
    error, steps = None, 0
    try:
        while time.monotonic() - t0 < CRASH_LIMIT_S:
            backend.step(action="RotateRight" if steps % 2 == 0 else "RotateLeft", agentId=0)
            steps += 1
    except BackendError as e:
        error = e
    finally:
        timer.cancel()
    took = time.monotonic() - killed.get("at", t0)
    message = " ".join(str(error).split()) if error is not None else None
    ok = error is not None and "Unity process" in str(error) and "\n" not in str(error)
    data = {"steps_before_kill": steps, "seconds_to_error": round(took, 2), "message": message}
    detail = f"error {took:.2f} s after the kill: {message}" if error else f"no error within {CRASH_LIMIT_S:g} s"
    return Check("crash", ok, time.monotonic() - t0, detail, data)


def run_checks(
    sim: SimConfig,
    *,
    scene: str = "FloorPlan201",
    preflight: bool = True,
    say: Callable[[str], None] = print,
) -> list[Check]:
    """Every check, printed through ``say`` as it finishes; a check that raises is a FAIL and the next one runs."""

    def make(cfg: SimConfig) -> ThorBackend:
        return ThorBackend(cfg, preflight=preflight)

    results: list[Check] = []

    def run(name: str, fn: Callable[[], Check]) -> None:
        t0 = time.monotonic()
        try:
            result = fn()
        except Exception as e:  # noqa: BLE001 - a failed check is reported, and the next one still runs
            result = Check(name, False, time.monotonic() - t0, f"{type(e).__name__}: {' '.join(str(e).split())}")
        results.append(result)
        say(result.line())

    backend: ThorBackend | None = None

    def start() -> Check:
        nonlocal backend
        t0 = time.monotonic()
        backend = make(sim)
        return check_start(backend, time.monotonic() - t0)

    run("start", start)
    for scene_type in ("static", "dynamic"):
        if backend is not None:
            run(f"furnlift-{scene_type}", lambda st=scene_type: check_furnlift(backend, sim, scene, st))
    if backend is not None:
        backend.stop()
    run("collect", lambda: check_collect(sim, scene, make))

    def crash() -> Check:
        victim = make(sim)
        try:
            return check_crash(victim, scene)
        finally:
            victim.stop()

    run("crash", crash)
    return results
