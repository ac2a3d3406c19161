"""``colman scene show``: one picture of a scene, its top-down map beside a few sample views.

Everything is read through the backend protocol (reset, ``GetReachablePositions``,
``GetPositionsObjectVisibleFrom`` the TV, ``TeleportFull`` for each view), so the same code shows an embedded room
and an AI2-THOR scene. The map uses the embedded geometry (walls, door) when the backend is the embedded one,
and the reachable cells and object boxes alone otherwise (see :mod:`colman.evaluation.topdown`).

Views: the first looks at the TV from the goal pose farthest from it (the TV and its surroundings in one view);
the others stand on reachable cells spread over the room (farthest-point sampling) and face the room's centre.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from colman.config import SimConfig
from colman.errors import BackendError, ConfigError
from colman.evaluation.recording_media import font
from colman.evaluation.topdown import (
    HEADING,
    TV,
    WALL_DECOR,
    MapTransform,
    Pose2D,
    RoomMap,
    class_colour,
    draw_room,
    draw_tv,
    heading,
    map_from_metadata,
    map_from_scene,
)
from colman.paths import file_target
from colman.sim import make_backend
from colman.sim.rooms import room_geometry, scene_name
from colman.tracking.atomic import atomic_write_bytes

ROTATIONS = (0.0, 90.0, 180.0, 270.0)
GAP = 6
SHEET_BG = (250, 250, 248)
INK = (20, 20, 24)
MARKER = (235, 40, 80)


def facing(frm: tuple[float, float], to: tuple[float, float]) -> float:
    """The rotation among 0/90/180/270 that faces most nearly from ``frm`` towards ``to`` (0 when they coincide)."""
    dx, dz = to[0] - frm[0], to[1] - frm[1]
    if abs(dx) < 1e-9 and abs(dz) < 1e-9:
        return 0.0
    return max(ROTATIONS, key=lambda r: math.sin(math.radians(r)) * dx + math.cos(math.radians(r)) * dz)


def view_poses(cells: np.ndarray, n: int, *, tv_view: Pose2D | None = None) -> list[Pose2D]:
    """``n`` poses for sample views: ``tv_view`` first (when given), then cells far from every pose so far
    (farthest-point sampling, deterministic), each facing the centroid of the cells."""
    if n <= 0 or not len(cells):
        return []
    centre = (float(cells[:, 0].mean()), float(cells[:, 1].mean()))
    poses: list[Pose2D] = [tv_view] if tv_view is not None else []
    chosen = [np.array(p[:2]) for p in poses]
    if not chosen:  # start from the cell farthest from the centre
        k = int(np.argmax(np.hypot(cells[:, 0] - centre[0], cells[:, 1] - centre[1])))
        chosen.append(cells[k])
        poses.append((float(cells[k][0]), float(cells[k][1]), facing(tuple(cells[k]), centre)))
    while len(poses) < min(n, len(cells)):
        d = np.min([np.hypot(cells[:, 0] - c[0], cells[:, 1] - c[1]) for c in chosen], axis=0)
        k = int(np.argmax(d))
        chosen.append(cells[k])
        poses.append((float(cells[k][0]), float(cells[k][1]), facing(tuple(cells[k]), centre)))
    return poses[:n]


# ---- reading the scene through the backend ----------------------------------------------------------------------
def _tv_view(backend: Any, tv: dict[str, Any], horizon: float) -> Pose2D | None:
    ev = backend.step(action="GetPositionsObjectVisibleFrom", objectId=tv["objectId"])
    poses = [p for p in ev.metadata.get("actionReturn") or []
             if abs(float(p.get("horizon", horizon)) - horizon) < 1e-3
             and float(p["rotation"]) % 90 < 1e-3]  # fmt: skip
    if not poses:
        return None
    c = tv["position"]

    def score(k: int) -> tuple[bool, float, int]:
        """Facing the TV within ~25 degrees first, then from as far as possible (more of the room in view)."""
        p = poses[k]
        dx, dz = c["x"] - float(p["x"]), c["z"] - float(p["z"])
        dist = math.hypot(dx, dz)
        a = math.radians(float(p["rotation"]))
        cos = (math.sin(a) * dx + math.cos(a) * dz) / dist if dist > 1e-9 else 1.0
        return (cos >= 0.9, dist if cos >= 0.9 else cos, -k)

    best = poses[max(range(len(poses)), key=score)]
    return (float(best["x"]), float(best["z"]), float(best["rotation"]) % 360)


def _frames(backend: Any, poses: Sequence[Pose2D], y: float, horizon: float) -> list[np.ndarray]:
    out = []
    for x, z, rot in poses:
        ev = backend.step(action="TeleportFull", agentId=0, position={"x": x, "y": y, "z": z},
                          rotation={"x": 0.0, "y": rot, "z": 0.0}, horizon=horizon, standing=True)  # fmt: skip
        if not ev.metadata.get("lastActionSuccess", True):
            raise BackendError(f"could not stand at ({x:.2f}, {z:.2f}) for a view: {ev.metadata.get('errorMessage')}")
        out.append(np.array(ev.events[0].frame, copy=True))
    return out


# ---- drawing the sheet ------------------------------------------------------------------------------------------
def _marker(img: Image.Image, t: MapTransform, pose: Pose2D, number: int, f: Any, r: float) -> None:
    d = ImageDraw.Draw(img)
    u, v = t.to_pixel(pose[0], pose[1])
    du, dv = heading(pose[2])
    pu, pv = -dv, du
    tip, base = (u + du * r * 2.2, v + dv * r * 2.2), (u + du * r * 0.8, v + dv * r * 0.8)
    d.polygon([tip, (base[0] + pu * r * 0.7, base[1] + pv * r * 0.7), (base[0] - pu * r * 0.7, base[1] - pv * r * 0.7)],
              fill=MARKER)  # fmt: skip
    d.ellipse((u - r, v - r, u + r, v + r), fill=MARKER, outline=HEADING)
    d.text((u, v), str(number), fill=(255, 255, 255), font=f, anchor="mm")


def _legend(room: RoomMap, width: int, f: Any) -> Image.Image:
    types = sorted({o.object_type for o in room.objects if o.on_floor and o.object_type not in WALL_DECOR} - {TV})
    items = [("Television (TV)", (12, 12, 16))] + [(t, class_colour(t)) for t in types] + [("view", MARKER)]
    lines: list[list[tuple[str, tuple[int, int, int]]]] = [[]]
    x = 0
    for name, colour in items:
        w = int(ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(name, font=f)) + 26
        if x + w > width and lines[-1]:
            lines.append([])
            x = 0
        lines[-1].append((name, colour))
        x += w
    lh = int(f.size * 1.5) + 2 if hasattr(f, "size") else 16
    img = Image.new("RGB", (width, lh * len(lines) + 4), SHEET_BG)
    d = ImageDraw.Draw(img)
    for row, line in enumerate(lines):
        x = 0
        for name, colour in line:
            y = 2 + row * lh
            d.rectangle((x, y + 2, x + 14, y + lh - 4), fill=colour, outline=INK)
            d.text((x + 18, y + 1), name, fill=INK, font=f)
            x += int(d.textlength(name, font=f)) + 26
    return img


def compose_sheet(room: RoomMap, poses: Sequence[Pose2D], frames: Sequence[np.ndarray], title: str,
                  view_size: int) -> Image.Image:  # fmt: skip
    """Title, map with numbered view markers, the views in a 2-column grid, and a colour legend."""
    f_title, f = font(max(14, view_size // 14)), font(max(11, view_size // 18))
    rows = max(1, math.ceil(len(frames) / 2))
    map_h = rows * view_size + (rows - 1) * GAP
    t = MapTransform.fit(room.bounds, map_h, max_width=int(map_h * 1.6), margin=10)
    m = draw_room(room, t)
    draw_tv(m, room, t)
    for k, p in enumerate(poses):
        _marker(m, t, p, k + 1, f, max(7.0, 0.5 * room.grid * t.scale))
    cols = min(2, len(frames))
    width = t.width + (GAP + cols * (view_size + GAP) if frames else 0)
    width = max(width, int(ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(title, font=f_title)) + GAP)
    legend = _legend(room, width, f)
    title_h = int(getattr(f_title, "size", 14) * 1.8)
    sheet = Image.new("RGB", (width + 2 * GAP, title_h + map_h + legend.height + 3 * GAP), SHEET_BG)
    d = ImageDraw.Draw(sheet)
    d.text((GAP, GAP // 2), title, fill=INK, font=f_title)
    sheet.paste(m, (GAP, title_h))
    for k, frame in enumerate(frames):
        view = Image.fromarray(np.ascontiguousarray(frame[..., :3]))
        if view.size != (view_size, view_size):
            view = view.resize((view_size, view_size), Image.BILINEAR)
        vd = ImageDraw.Draw(view)
        x, z, rot = poses[k]
        label = f"{k + 1}: ({x:.2f}, {z:.2f}) {int(rot)}°"
        box = vd.textbbox((0, 0), label, font=f)
        vd.rectangle((0, 0, box[2] + 8, box[3] + 6), fill=(0, 0, 0))
        vd.text((4, 3), label, fill=(255, 255, 255), font=f)
        px = GAP + t.width + GAP + (k % 2) * (view_size + GAP)
        py = title_h + (k // 2) * (view_size + GAP)
        sheet.paste(view, (px, py))
    sheet.paste(legend, (GAP, title_h + map_h + GAP))
    return sheet


def show_scene(scene: str, sim: SimConfig, *, out: str | Path | None = None, views: int = 4,
               view_size: int = 224, map_source: str = "auto") -> dict[str, Any]:  # fmt: skip
    """Write the map-and-views picture of ``scene`` to ``out`` (default ``<scene>.png``); returns what it shows.

    map_source: "auto" (the embedded geometry on the embedded backend, metadata otherwise) or "metadata" (the
    reachable cells and object boxes alone, as for AI2-THOR, on any backend).
    """
    if not 0 <= views <= 12:
        raise ConfigError(f"--views {views} is out of range; pass 0 to 12")
    if not 32 <= view_size <= 1024:
        raise ConfigError(f"--view-size {view_size} is out of range; pass 32 to 1024 pixels")
    scene = scene_name(sim.backend, scene)  # one-line ConfigError for an unknown embedded room, before anything runs
    target = Path(out) if out is not None else Path(f"{scene}.png")
    file_target(target, "--out", ".png")
    if target.exists() and target.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n":  # replace a picture, never other data
        raise ConfigError(f"--out {target} exists and is not a PNG picture; choose another file name")
    backend = make_backend(sim.replace(agents=1, size=view_size))
    try:
        ev = backend.reset(scene)
        objects = list(ev.metadata["objects"])
        reach = backend.step(action="GetReachablePositions").metadata.get("actionReturn") or []
        if not reach:
            raise BackendError(f"the backend returned no reachable positions for {scene}; the scene failed to load")
        tvs = sorted((o for o in objects if o["objectType"] == TV), key=lambda o: o["objectId"])
        tv_id = tvs[0]["objectId"] if tvs else None
        geometry = room_geometry(sim.backend, scene) if map_source != "metadata" else None
        if geometry is not None:
            room = map_from_scene(geometry, objects, reach, grid=sim.grid_size, tv_id=tv_id)
        else:
            room = map_from_metadata(objects, reach, sim.grid_size, name=scene, tv_id=tv_id)
        tv_view = _tv_view(backend, tvs[0], sim.horizon) if tvs else None
        poses = view_poses(room.cells, views, tv_view=tv_view)
        frames = _frames(backend, poses, float(reach[0].get("y", 0.9)), sim.horizon)
    finally:
        backend.stop()
    b = room.bounds
    n_obj = sum(1 for o in objects if o["objectType"] != "Floor")
    tv_at = f"TV at ({tvs[0]['position']['x']:.2f}, {tvs[0]['position']['z']:.2f})" if tvs else "no TV"
    title = (f"{scene} ({sim.backend}): {b[2] - b[0]:.2f} x {b[3] - b[1]:.2f} m, {len(room.cells)} reachable cells, "
             f"{n_obj} objects, {tv_at}")  # fmt: skip
    sheet = compose_sheet(room, poses, frames, title, view_size)
    buf = io.BytesIO()
    sheet.save(buf, format="PNG", optimize=True)
    atomic_write_bytes(target, buf.getvalue())
    return {"scene": scene, "backend": sim.backend, "out": target, "title": title, "size": sheet.size,
            "views": poses, "reachable": len(room.cells), "objects": n_obj, "map": room.source}  # fmt: skip
