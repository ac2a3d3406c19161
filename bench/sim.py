"""Embedded simulator speed: FurnLift stepping at 84x84 and labelled 224x224 collection frames, per core.

Both are measured against the simple straightforward renderer (``render_naive``: every part slab-tested on
every pixel, nothing cached) in the same run, so the ratio shows what the caches and the design buy.
Rates use process CPU time (one process, OMP_NUM_THREADS=1), so other load on the machine inflates them less
than wall time would; wall-time rates are saved alongside. FurnLift: each joint step both agents act, agent
0's success flag is read after its step and both agents' frame, masks and metadata after agent 1's; a new TV
(remove, place, teleport both agents) every 250 joint steps, all inside the timing. Collection: the timed
positions differ from the warm-up ones (no frame is served from a cache).

Pooled: 16 controllers in one process (what ``--trainer batched --envs 16`` holds), each walking random episodes of
the 20 training rooms, with the process's one view cache (each controller adds its 256 MB) against the same
controllers each with a private 256 MB cache (no pooling), in the same run, after the same warm-up;
and the same at 16 MB per controller, where the private caches overflow within the warm-up (as 256 MB ones do over
a long run on the 20 rooms, about 1 GB of views).

    OMP_NUM_THREADS=1 python bench/sim.py            # about a minute
"""

from __future__ import annotations

import os
import random
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from _common import Bench  # noqa: E402
from colman.sim.embedded import EmbeddedController  # noqa: E402
from colman.sim.embedded.controller.world import agent_parts  # noqa: E402
from colman.sim.embedded.rendering.buffers import Parts  # noqa: E402
from colman.sim.embedded.rendering.render import render_naive  # noqa: E402
from colman.sim.embedded.rendering.views import ViewCache  # noqa: E402

ACTIONS = ("MoveAhead", "RotateLeft", "RotateRight", "Pass")  # the FurnLift action set (Pickup moves nothing)
SCENE = "FloorPlan201"
TRAIN_ROOMS = [f"FloorPlan{n}" for n in range(201, 221)]
POOL = 16  # controllers in one process
POOL_WARM, POOL_TIMED = 400, 150  # joint steps per controller, episodes of 100


class Clock:
    def __init__(self) -> None:
        self.cpu, self.wall = time.process_time(), time.perf_counter()

    def rates(self, n: int) -> tuple[float, float]:
        return n / (time.process_time() - self.cpu), n / (time.perf_counter() - self.wall)


def furnlift_episode_start(c: EmbeddedController, seed: int) -> None:
    """What a dynamic FurnLift episode does first: a fresh TV on the floor, agents at random free cells."""
    c.step(action="DisableAllObjectsOfType", objectType="Television")
    c.step(action="CreateObjectOnFloor", objectType="Television", seed=seed)
    rng = random.Random(seed)
    for agent in range(2):
        for _ in range(20):
            i, j = rng.choice(c.reachable_cells())
            ev = c.step(action="TeleportFull", position={"x": i * 0.25, "y": 0.9, "z": j * 0.25},
                        rotation=rng.choice((0, 90, 180, 270)), horizon=0, agentId=agent)  # fmt: skip
            if ev.metadata["lastActionSuccess"]:
                break


def read_all(ev) -> None:  # noqa: ANN001
    """What the task and the trainer read after a joint step: each agent's frame, masks and metadata."""
    for e in ev.events:
        _ = e.frame
        masks = e.instance_masks
        for o in e.metadata["objects"]:
            if o["objectType"] == "Television" and o["objectId"] in masks:
                masks[o["objectId"]]


def furnlift(c: EmbeddedController, joint_steps: int, seed: int, episode: int = 250) -> int:
    rng = random.Random(seed)
    done = 0
    while done < joint_steps:
        furnlift_episode_start(c, seed + done)
        for _ in range(min(episode, joint_steps - done)):
            c.step(action=rng.choice(ACTIONS), agentId=0).metadata["lastActionSuccess"]
            read_all(c.step(action=rng.choice(ACTIONS), agentId=1))
            done += 1
    return 2 * done


def furnlift_naive(c: EmbeddedController, joint_steps: int, seed: int) -> int:
    """The same loop, but every frame drawn from scratch by the naive renderer, visibility from its ids."""
    rng = random.Random(seed)
    furnlift_episode_start(c, seed)
    for _ in range(joint_steps):
        c.step(action=rng.choice(ACTIONS), agentId=0)
        c.step(action=rng.choice(ACTIONS), agentId=1)
        for k, pose in enumerate(c.poses):
            others = [agent_parts(j, p) for j, p in enumerate(c.poses) if j != k]
            parts = Parts.concat([c.table.static_parts, c.table.moving_parts, *others])
            view = render_naive(c.renderer, pose.eye(), pose.rotation, pose.horizon, parts)
            seen = view.counts[np.minimum(c.table.ids, len(view.counts) - 1)] > 0
            [{"objectId": o.object_id, "visible": bool(v)} for o, v in zip(c.table.objects, seen, strict=True)]
            tv = [i for i, o in enumerate(c.table.objects) if o.object_type == "Television"]
            if tv:
                _ = view.ids == c.table.ids[tv[0]]
    return 2 * joint_steps


def pooled(private: bool, mb: int = 256) -> tuple[float, float, float]:
    """(agent-steps/s per core, wall agent-steps/s, MB of views held) of POOL controllers in turns, after warm-up,
    each with ``mb`` MB of cache."""
    cs = [EmbeddedController(scene=TRAIN_ROOMS[k % 20], seed=k, width=84, height=84, cacheMB=mb) for k in range(POOL)]
    if private:  # each its own cache, as every controller had before the process's one
        for c in cs:
            c.cache = ViewCache(mb * 2**20)
    rngs = [random.Random(k) for k in range(POOL)]

    def walk(joint_steps: int) -> int:
        for start in range(0, joint_steps, 100):
            for k, c in enumerate(cs):
                c.reset(rngs[k].choice(TRAIN_ROOMS), seed=rngs[k].randrange(10**6))
                furnlift_episode_start(c, rngs[k].randrange(10**6))
                for _ in range(min(100, joint_steps - start)):
                    c.step(action=rngs[k].choice(ACTIONS), agentId=0).metadata["lastActionSuccess"]
                    read_all(c.step(action=rngs[k].choice(ACTIONS), agentId=1))
        return 2 * joint_steps * len(cs)

    walk(POOL_WARM)
    clock = Clock()
    n = walk(POOL_TIMED)
    cpu, wall = clock.rates(n)
    caches = {id(c.cache): c.cache for c in cs}
    held = sum(cache.bytes for cache in caches.values())
    for c in cs:
        c.stop()
    return cpu, wall, held / 2**20


def labelled(e) -> None:  # noqa: ANN001
    """A collection frame: the RGB frame, every visible object's mask and pixel count, 2D boxes."""
    _ = e.frame
    _ = [e.instance_masks[oid] for oid in e.instance_masks]
    _ = e.instance_counts, e.instance_detections2D


def collection(c: EmbeddedController, positions: int, naive: bool = False, seed: int = 1) -> int:
    """Agent 0 visits positions and turns 12 x 30 degrees (agent 1 stands still, in the room)."""
    cells = c.reachable_cells()
    rng = random.Random(seed)
    frames = 0
    for _ in range(positions):
        i, j = rng.choice(cells)
        if not c.step(action="TeleportFull", position={"x": i * 0.25, "y": 0.9, "z": j * 0.25}, rotation=0,
                      horizon=0).metadata["lastActionSuccess"]:  # fmt: skip
            continue
        for _turn in range(12):
            ev = c.step(action="RotateRight")
            if naive:
                pose = c.poses[0]
                parts = Parts.concat([c.table.static_parts, c.table.moving_parts, agent_parts(1, c.poses[1])])
                view = render_naive(c.renderer, pose.eye(), pose.rotation, pose.horizon, parts)
                for oid in np.flatnonzero(view.counts):
                    _ = view.ids == oid
            else:
                labelled(ev.events[0])
            frames += 1
    return frames


def main() -> int:
    bench = Bench("sim")
    # ---- FurnLift at 84x84 ---------------------------------------------------------------------------------
    c = EmbeddedController(scene=SCENE, seed=0, width=84, height=84)
    clock = Clock()
    n = furnlift(c, 2000, seed=1)
    cold_cpu, cold_wall = clock.rates(n)
    furnlift(c, 20000, seed=2)  # warm the caches as a long training run does
    clock = Clock()
    n = furnlift(c, 10000, seed=3)
    warm_cpu, warm_wall = clock.rates(n)
    base = EmbeddedController(scene=SCENE, seed=0, width=84, height=84)
    clock = Clock()
    nb = furnlift_naive(base, 60, seed=3)
    naive_cpu, naive_wall = clock.rates(nb)
    sprites = getattr(c.cache, "agent_sprites", None)  # (absent before the sprite cache moved to the view cache)
    bench.compare("furnlift84.agent_steps_per_s", warm_cpu, naive_cpu, "agent-steps/s/core", wall=warm_wall,
                  baseline_wall=naive_wall, cache_mb=c.cache.bytes / 2**20,
                  agent_sprites=None if sprites is None else len(sprites),
                  agent_sprite_mb=None if sprites is None else c.cache.sprite_bytes / 2**20)  # fmt: skip
    bench.report("furnlift84.first_2000_joint_steps", cold_cpu, "agent-steps/s/core", wall=cold_wall)
    t0 = time.process_time()
    tv = c.scene.television.object_id
    c.reset(SCENE, seed=0)
    for _ in range(5):
        c.step(action="GetPositionsObjectVisibleFrom", objectId=tv)
    bench.report("furnlift84.visible_from_ms", (time.process_time() - t0) / 5 * 1e3, "ms")
    # ---- 16 controllers in one process over the 20 training rooms: the process's view cache -------------------
    c.stop()  # the pool starts from an empty cache: FloorPlan201's views above would otherwise count for it
    base.stop()
    shared_cpu, shared_wall, shared_mb = pooled(private=False)
    private_cpu, private_wall, private_mb = pooled(private=True)
    bench.compare("furnlift84_pool16.agent_steps_per_s", shared_cpu, private_cpu, "agent-steps/s/core",
                  wall=shared_wall, baseline_wall=private_wall, views_mb=shared_mb, baseline_views_mb=private_mb)  # fmt: skip
    # 16 MB each: the private caches overflow within the warm-up, as 256 MB ones do over a long run on 20 rooms
    shared_cpu, shared_wall, shared_mb = pooled(private=False, mb=16)
    private_cpu, private_wall, private_mb = pooled(private=True, mb=16)
    bench.compare("furnlift84_pool16_16mb.agent_steps_per_s", shared_cpu, private_cpu, "agent-steps/s/core",
                  wall=shared_wall, baseline_wall=private_wall, views_mb=shared_mb, baseline_views_mb=private_mb)  # fmt: skip
    # ---- collection at 224x224, 30 degree turns --------------------------------------------------------------
    c = EmbeddedController(scene=SCENE, seed=0, width=224, height=224, rotateStepDegrees=30.0, cacheMB=0,
                           visibilityDistance=1.5)  # fmt: skip
    collection(c, 3, seed=0)  # warm-up at other positions than the timed ones
    clock = Clock()
    n = collection(c, 25)
    col_cpu, col_wall = clock.rates(n)
    clock = Clock()
    nb = collection(c, 2, naive=True)
    coln_cpu, coln_wall = clock.rates(nb)
    bench.compare("collect224.labelled_frames_per_s", col_cpu, coln_cpu, "frames/s/core", wall=col_wall,
                  baseline_wall=coln_wall)  # fmt: skip
    print(f"saved {bench.save()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
