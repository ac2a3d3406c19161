"""Labels of one frame from a backend event: objects in view, 2D boxes, visible-pixel fractions, soft target.

Pure functions of the event's metadata and instance masks, so they run the same on both backends.

The soft target follows the paper (II-C: "the proportion of object presence and visibility in visual input"):
the share of the frame's pixels that each of the 50 classes covers, normalised over those classes, from the
instance masks. The public COLMAN code instead softmaxed a binary presence vector of the objects flagged visible;
we use pixel shares because that is what the paper describes and it weighs a wall-filling sofa above a pen.
Pixels count whether or not the object is within the visibility distance: CLIP sees the whole image, while the
metadata's ``visible`` flag (kept per object) is the task's 1.25 m rule.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from colman.classes import CLASS_INDEX


def pose_of(metadata: Mapping[str, Any]) -> dict[str, float]:
    """An agent's pose (x, y, z, rotation, horizon) from its event metadata."""
    a = metadata["agent"]
    p, r = a["position"], a["rotation"]
    return {
        "x": round(float(p["x"]), 4),
        "y": round(float(p["y"]), 4),
        "z": round(float(p["z"]), 4),
        "rotation": round(float(r["y"]), 2) % 360,
        "horizon": round(float(a.get("cameraHorizon", 0.0)), 2),
    }


def scene_objects(metadata: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The scene's objects with their 3D axis-aligned boxes (stored once per shard: they do not move while we collect)."""
    out = []
    for o in metadata["objects"]:
        box = o.get("axisAlignedBoundingBox") or {}
        out.append(
            {
                "id": o["objectId"],
                "type": o["objectType"],
                "position": {k: round(float(v), 4) for k, v in o["position"].items()},
                "aabb": {
                    "center": {k: round(float(v), 4) for k, v in (box.get("center") or {}).items()},
                    "size": {k: round(float(v), 4) for k, v in (box.get("size") or {}).items()},
                },
            }
        )
    return out


def frame_labels(event: Any) -> dict[str, Any]:
    """Per-frame labels: objects in view with box, pixels, fraction, visible flag, distance; the soft target."""
    meta = event.metadata
    masks = event.instance_masks or {}
    boxes = event.instance_detections2D or {}
    # The embedded simulator also offers per-object pixel counts it has already computed (a colman extension);
    # elsewhere they are counted from the masks.
    counts = getattr(event, "instance_counts", None)
    frame = event.frame
    total = float(frame.shape[0] * frame.shape[1])
    by_id = {o["objectId"]: o for o in meta["objects"]}
    in_view: list[dict[str, Any]] = []
    class_pixels: dict[int, int] = {}
    for oid in masks:
        obj = by_id.get(oid)
        if obj is None:  # structure or the other agent: not a scene object
            continue
        pixels = int(counts[oid]) if counts is not None else int(np.count_nonzero(masks[oid]))
        if pixels == 0:
            continue
        box = boxes.get(oid)
        in_view.append(
            {
                "id": oid,
                "type": obj["objectType"],
                "box": [int(v) for v in box] if box is not None else _mask_box(masks[oid]),
                "pixels": pixels,
                "fraction": round(pixels / total, 6),
                "visible": bool(obj.get("visible", False)),
                "distance": round(float(obj.get("distance", 0.0)), 4),
            }
        )
        ci = CLASS_INDEX.get(obj["objectType"])
        if ci is not None:
            class_pixels[ci] = class_pixels.get(ci, 0) + pixels
    return {
        "visible": sorted(o["objectId"] for o in meta["objects"] if o.get("visible")),
        "in_view": in_view,
        "target": soft_target(class_pixels),
    }


def soft_target(class_pixels: Mapping[int, int]) -> list[list[float]]:
    """``[[class_index, share], ...]`` with shares summing to 1 (empty when no class is in view)."""
    total = sum(class_pixels.values())
    if total <= 0:
        return []
    return [[ci, round(px / total, 6)] for ci, px in sorted(class_pixels.items())]


def _mask_box(mask: np.ndarray) -> list[int]:
    """(x1, y1, x2, y2) pixel box of a mask, inclusive, as AI2-THOR's instance_detections2D gives it."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return [int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])]
