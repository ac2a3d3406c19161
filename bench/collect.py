"""Collection throughput: labelled 224x224 frames/s written to disk, serial and with one worker per core.

Baselines measured in the same run: the simulator alone (render + masks + boxes of the same kind of frames, no
labels, no disk) shows how much of the cost is collection's own; the goal is COLMAN's 400k frames in 15 minutes
(>= 450 frames/s on 2 cores). Short: a few hundred frames per mode.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import Bench  # noqa: E402
from colman.config.collect import CollectConfig  # noqa: E402
from colman.config.sim import SimConfig  # noqa: E402
from colman.data.collect import collect_dataset  # noqa: E402
from colman.data.resume import collection_sim  # noqa: E402

SCENES = "FloorPlan201,FloorPlan202,FloorPlan203,FloorPlan204"
# Positions per scene. Each scene costs a fixed set-up (layout, furnishing, reachability, static geometry) that a
# real collection spreads over many positions (COLMAN's 400k frames from 20 rooms are ~1,700 positions per room);
# with 16 positions per room that set-up is a third of the time, so the default measures 64 (3,072 frames, ~15 s).
POSITIONS = int(os.environ.get("COLMAN_BENCH_POSITIONS", "64"))


def sim_only(cfg: CollectConfig, frames: int) -> float:
    """frames/s of the bare simulator: teleport to new positions and turn, reading frame, masks and boxes."""
    from colman.sim import make_backend

    backend = make_backend(collection_sim(SimConfig(), cfg))
    backend.reset("FloorPlan201")
    cells = backend.step(action="GetReachablePositions").metadata["actionReturn"]
    n, t0, k = 0, time.perf_counter(), 0
    while n < frames:
        c = cells[k % len(cells)]
        k += 7
        ev = backend.step(action="TeleportFull", position=c, rotation={"y": 0.0}, horizon=0.0, standing=True, agentId=0)
        for turn in range(12):
            if turn:
                ev = backend.step(action="RotateRight", degrees=30.0, agentId=0)
            e = ev.events[0]
            _ = e.frame, e.metadata["objects"], e.instance_masks, e.instance_detections2D
            n += 1
    return n / (time.perf_counter() - t0)


def main() -> None:
    b = Bench("collect")
    tmp = Path(tempfile.mkdtemp(prefix="colman-bench-collect-"))
    try:
        fps = {}
        for mode, kw in (("serial", {"serial": True}), ("workers2", {"workers": 2})):
            cfg = CollectConfig(scenes=SCENES, positions_per_scene=POSITIONS, shard_positions=16, progress=False, **kw)
            res = collect_dataset(cfg, SimConfig(), seed=1, out=tmp / mode, log=lambda s: None)
            fps[mode] = res.frames_per_s
            b.report(f"{mode}.frames", res.frames_new, "frames")
        single = sim_only(CollectConfig(), 12 * POSITIONS)
        b.compare("serial.frames_per_s", fps["serial"], single, "frames/s", baseline_is="simulator alone, 1 process")
        b.compare("workers2.frames_per_s", fps["workers2"], fps["serial"], "frames/s", baseline_is="serial collection")
        b.compare("workers2.vs_goal", fps["workers2"], 450.0, "frames/s", baseline_is="goal: 400k frames in 15 min")
        b.report("cpus", os.cpu_count() or 0, "cores")
        b.report("load_average_1min", os.getloadavg()[0], "runnable")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(b.save())


if __name__ == "__main__":
    main()
