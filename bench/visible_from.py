"""``GetPositionsObjectVisibleFrom`` on the real task's placements: the probing algorithm against the reference.

As a dynamic episode's set-up asks it: in each of the 20 training rooms (84x84), a TV placed on a seeded reachable
spot at one of 4 rotations, then the call. Each placement is answered by ``visible_poses`` and by
``visible_poses_reference`` (every pose's region drawn: the plain algorithm) in turns, in the same process; the
figures are process CPU ms per call over all placements, and the two answers must be equal.

    OMP_NUM_THREADS=1 python bench/visible_from.py       # about 10 seconds
"""

from __future__ import annotations

import os
import random
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402
from colman.scenes import SCENE_SETS  # noqa: E402
from colman.sim.embedded import EmbeddedController  # noqa: E402
from colman.sim.embedded.controller.visibility import visible_poses, visible_poses_reference  # noqa: E402

PLACEMENTS = 100


def main() -> int:
    bench = Bench("visible_from")
    rooms = SCENE_SETS["living-train"]
    controllers = {room: EmbeddedController(scene=room, seed=0, width=84, height=84) for room in rooms}
    rng = random.Random(0)
    spent = {"probing": 0.0, "reference": 0.0}
    done = poses = 0
    while done < PLACEMENTS:
        room = rooms[done % len(rooms)]
        c = controllers[room]
        c.reset(room, seed=0)
        c.step(action="DisableAllObjectsOfType", objectType="Television")
        spots = c.step(action="GetReachablePositions").metadata["actionReturn"]
        spot = spots[rng.randrange(len(spots))]
        ev = c.step(action="CreateObjectOnFloor", objectType="Television", position=spot,
                    rotation={"y": 90.0 * rng.randrange(4)})  # fmt: skip
        if not ev.metadata["lastActionSuccess"]:
            continue
        c.step(action="GetReachablePositions")  # as the task asks before the call (the free area is memoised)
        i = c.table.index(ev.metadata["actionReturn"])
        answers = []
        for name, fn in (("probing", visible_poses), ("reference", visible_poses_reference))[:: 1 - 2 * (done % 2)]:
            t0 = time.process_time()
            answers.append(fn(c, i, [0.0]))
            spent[name] += time.process_time() - t0
        if answers[0] != answers[1]:
            print(f"the two answers differ in {room}", file=sys.stderr)
            return 1
        done += 1
        poses += len(answers[0])
    fast, base = spent["probing"] / done * 1e3, spent["reference"] / done * 1e3
    bench.compare("furnlift84_train.ms_per_call", fast, base, "ms", placements=done, poses_per_call=poses / done)
    print(f"saved {bench.save()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
