"""Save a few views of the embedded living rooms as PNG, so a person can look at them.

    python scripts/render_rooms.py                       # FloorPlan201, 205, 212, 226 -> docs/images/rooms/
    python scripts/render_rooms.py --scenes FloorPlan207 --size 224 --out /tmp/rooms

For each scene: the view of agent 0 looking at the TV (a pose from GetPositionsObjectVisibleFrom, the other
agent standing in view), a wide view across the room, and a top-down map (floor, furniture footprints, TV in
red, agents as dots). Files are written atomically.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from colman.sim.embedded import EmbeddedController
from colman.sim.embedded.rooms.scene import Scene
from colman.tracking.atomic import atomic_write_bytes

DEFAULT_SCENES = ("FloorPlan201", "FloorPlan205", "FloorPlan212", "FloorPlan226")


def _png(image: Image.Image) -> bytes:
    buf = io.BytesIO()
    image.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def top_down(scene: Scene, agents: list[tuple[float, float]], px_per_m: int = 40) -> Image.Image:
    """A plan of the room: floor rectangles, footprints of floor-standing objects, the TV, the agents."""
    x0, z0, x1, z1 = scene.bounds
    w, h = int((x1 - x0) * px_per_m) + 1, int((z1 - z0) * px_per_m) + 1
    img = Image.new("RGB", (w, h), (40, 40, 40))
    d = ImageDraw.Draw(img)

    def box(r, **kw):  # noqa: ANN001, ANN003 - local helper; z grows downwards in the image
        d.rectangle([(r[0] - x0) * px_per_m, (z1 - r[3]) * px_per_m, (r[2] - x0) * px_per_m,
                     (z1 - r[1]) * px_per_m], **kw)  # fmt: skip

    for r in scene.floor_rects:
        box(r, fill=(205, 195, 175))
    for o in scene.objects:
        if o.obstacle and o.parent is None and o.object_type != "Floor":
            box(o.footprint, fill=(120, 100, 80), outline=(60, 50, 40))
    box(scene.television.footprint, fill=(220, 30, 30))
    for k, (x, z) in enumerate(agents):
        cx, cz = (x - x0) * px_per_m, (z1 - z) * px_per_m
        d.ellipse([cx - 5, cz - 5, cx + 5, cz + 5], fill=[(245, 130, 25), (25, 185, 190)][k % 2])
    return img


def render_scene(name: str, size: int, out: Path) -> list[Path]:
    c = EmbeddedController(scene=name, seed=0, width=size, height=size)
    tv = c.scene.television.object_id
    poses = c.step(action="GetPositionsObjectVisibleFrom", objectId=tv).metadata["actionReturn"]
    written = []
    # 1: looking at the TV from as far as the visibility rule allows, the other agent somewhere in view
    tx, _, tz = c.scene.television.center
    p = max(poses, key=lambda q: (q["x"] - tx) ** 2 + (q["z"] - tz) ** 2)
    c.step(action="TeleportFull", position=p, rotation=p["rotation"], horizon=0, agentId=0)
    a = np.radians(p["rotation"])
    for dist in (1.0, 1.25, 1.5, 0.75, 2.0):
        q = {"x": round(p["x"] + np.sin(a) * dist - np.cos(a) * 0.5, 2), "y": 0.9,
             "z": round(p["z"] + np.cos(a) * dist + np.sin(a) * 0.5, 2)}  # fmt: skip
        q = {"x": round(q["x"] / 0.25) * 0.25, "y": 0.9, "z": round(q["z"] / 0.25) * 0.25}
        if c.step(action="TeleportFull", position=q, rotation=(p["rotation"] + 90) % 360, agentId=1).metadata[
            "lastActionSuccess"
        ]:
            break
    views = [c.last_event.events[0].frame]
    # 2: from the reachable cell nearest the middle of the room, facing the TV
    x0, z0, x1, z1 = c.scene.bounds
    cells = c.reachable_cells()
    i, j = min(cells, key=lambda ij: (ij[0] * 0.25 - (x0 + x1) / 2) ** 2 + (ij[1] * 0.25 - (z0 + z1) / 2) ** 2)
    yaw = float(np.degrees(np.arctan2(tx - i * 0.25, tz - j * 0.25)) % 360)
    yaw = round(yaw / 90) * 90 % 360
    ev = c.step(action="TeleportFull", position={"x": i * 0.25, "y": 0.9, "z": j * 0.25}, rotation=yaw, horizon=0)
    views.append(ev.events[0].frame)
    strip = Image.new("RGB", (size * 2 + 8, size), (255, 255, 255))
    for k, v in enumerate(views):
        strip.paste(Image.fromarray(v), (k * (size + 8), 0))
    target = out / f"{name}_views.png"
    atomic_write_bytes(target, _png(strip))
    written.append(target)
    agents = [(e.metadata["agent"]["position"]["x"], e.metadata["agent"]["position"]["z"]) for e in ev.events]
    target = out / f"{name}_map.png"
    atomic_write_bytes(target, _png(top_down(c.scene, agents)))
    written.append(target)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default=",".join(DEFAULT_SCENES), help="comma-separated scene names")
    ap.add_argument("--size", type=int, default=224, help="frame width and height in pixels")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "images" / "rooms")
    args = ap.parse_args(argv)
    for name in [s.strip() for s in args.scenes.split(",") if s.strip()]:
        for path in render_scene(name, args.size, args.out):
            print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
