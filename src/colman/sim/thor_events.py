"""AI2-THOR events in the shape of colman's backend protocol (``colman.sim.protocol``).

ai2thor 5.0.0 returns an ``ai2thor.server.Event`` for one agent and a ``MultiAgentEvent`` (``server.py:331``) with
``.events[i]`` per agent otherwise. colman always hands out a multi-agent event, with:

- frames resized from the render size (300x300 by default, as the COLMAN code rendered) to ``SimConfig.size`` with area
  averaging, and instance masks resized consistently with nearest-neighbour sampling of the instance segmentation
  frame, so a mask never blends two objects; 2D detections are recomputed from the resized masks, as ai2thor computes
  them from its masks (``server.py`` ``LazyInstanceDetections2D.mask_bounding_box``: ``(cmin, rmin, cmax, rmax)``);
- ``sceneName`` without AI2-THOR's ``_physics`` suffix (``controller.py`` ``normalize_scene`` adds it), so both
  backends name scenes ``FloorPlan201``;
- objects colman removed from the scene (see ``thor_emulate``) left out of ``metadata["objects"]``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np


def nearest_indices(src: int, dst: int) -> np.ndarray:
    """Source index sampled by each of ``dst`` output pixels: the pixel whose centre is nearest.

    Output pixel i covers [i, i+1) * src/dst; its centre (i + 0.5) * src/dst falls in source pixel floor(...).
    """
    return np.minimum(((np.arange(dst) + 0.5) * src / dst).astype(np.int64), src - 1)


def resize_nearest(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest-neighbour resize of an (H, W, ...) array: labels and masks keep their exact values."""
    if image.shape[0] == height and image.shape[1] == width:
        return image
    rows = nearest_indices(image.shape[0], height)
    cols = nearest_indices(image.shape[1], width)
    return image[np.ix_(rows, cols)]


def resize_frame(frame: np.ndarray, height: int, width: int) -> np.ndarray:
    """Area-averaged resize of an RGB frame (what cv2 calls INTER_AREA), uint8 in and out."""
    if frame.shape[0] == height and frame.shape[1] == width:
        return np.ascontiguousarray(frame)
    import cv2  # installed with ai2thor

    return cv2.resize(np.ascontiguousarray(frame), (width, height), interpolation=cv2.INTER_AREA)


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x1, y1, x2, y2) = (cmin, rmin, cmax, rmax) inclusive, as ai2thor's detections; None for an empty mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])


def _pack_rgb(seg: np.ndarray) -> np.ndarray:
    seg = seg.astype(np.uint32)
    return (seg[..., 0] << 16) | (seg[..., 1] << 8) | seg[..., 2]


class InstanceMasks(Mapping[str, np.ndarray]):
    """objectId -> (H, W) bool mask, built lazily from a (resized) instance segmentation frame.

    ``colors`` is ``metadata["colors"]`` (``[{"name": objectId, "color": [r, g, b]}, ...]``, the list
    ``server.py`` ``Event.process_colors`` reads); names without ``|`` are classes, not instances, and are skipped.
    Only objects with at least one pixel are keys, as in ai2thor's ``LazyInstanceSegmentationMasks``.
    """

    def __init__(self, segmentation: np.ndarray | None, colors: Sequence[Mapping[str, Any]], hidden: set[str]) -> None:
        self._keys = None if segmentation is None else _pack_rgb(segmentation)
        self._color = {
            c["name"]: (int(c["color"][0]) << 16) | (int(c["color"][1]) << 8) | int(c["color"][2])
            for c in colors
            if "|" in str(c.get("name", "")) and c["name"] not in hidden
        }
        self._cache: dict[str, np.ndarray] = {}
        self._present: list[str] | None = None

    def _ids(self) -> list[str]:
        if self._present is None:
            if self._keys is None:
                self._present = []
            else:
                there = set(np.unique(self._keys).tolist())
                self._present = [k for k, v in self._color.items() if v in there]
        return self._present

    def __getitem__(self, object_id: str) -> np.ndarray:
        if object_id in self._cache:
            return self._cache[object_id]
        if self._keys is None or object_id not in self._color:
            raise KeyError(object_id)
        mask = self._keys == self._color[object_id]
        if not mask.any():
            raise KeyError(object_id)
        self._cache[object_id] = mask
        return mask

    def __iter__(self) -> Iterator[str]:
        return iter(self._ids())

    def __len__(self) -> int:
        return len(self._ids())

    def __contains__(self, object_id: object) -> bool:
        return object_id in self._ids()


class Detections2D(Mapping[str, tuple[int, int, int, int]]):
    """objectId -> (x1, y1, x2, y2) of its resized mask."""

    def __init__(self, masks: InstanceMasks) -> None:
        self._masks = masks

    def __getitem__(self, object_id: str) -> tuple[int, int, int, int]:
        box = mask_box(self._masks[object_id])
        assert box is not None  # masks only hold non-empty entries
        return box

    def __iter__(self) -> Iterator[str]:
        return iter(self._masks)

    def __len__(self) -> int:
        return len(self._masks)


def convert_metadata(raw: Mapping[str, Any], hidden: set[str]) -> dict[str, Any]:
    """One agent's metadata in colman's shape: a plain dict, scene name without ``_physics``, hidden objects out.

    Object dicts are shared with ai2thor's event (not copied): colman only reads them.
    """
    meta = dict(raw)
    scene = meta.get("sceneName")
    if isinstance(scene, str) and scene.endswith("_physics"):
        meta["sceneName"] = scene[: -len("_physics")]
    objects = meta.get("objects") or []
    if hidden:
        objects = [o for o in objects if o.get("objectId") not in hidden]
    meta["objects"] = list(objects)
    return meta


class ThorEvent:
    """What one agent sees and knows, from one ``ai2thor.server.Event`` (protocol ``Event``).

    Frames and masks are resized on first access: each ``step`` returns every agent's event, but a training step
    reads only some of them, and an emulated action's intermediate events are never looked at.
    """

    def __init__(self, raw: Any, size: int, hidden: set[str]) -> None:
        self.metadata: dict[str, Any] = convert_metadata(raw.metadata, hidden)
        self._raw, self._size, self._hidden = raw, size, hidden
        self._frame: np.ndarray | None = None
        self._depth: np.ndarray | None = None
        self._masks: InstanceMasks | None = None
        self._depth_done = False

    @property
    def frame(self) -> np.ndarray:
        if self._frame is None:
            frame, size = self._raw.frame, self._size
            self._frame = (
                np.zeros((size, size, 3), np.uint8) if frame is None else resize_frame(frame[:, :, :3], size, size)
            )
        return self._frame

    @property
    def depth_frame(self) -> np.ndarray | None:
        if not self._depth_done:
            depth = getattr(self._raw, "depth_frame", None)
            self._depth = (
                None if depth is None else resize_nearest(np.asarray(depth, np.float32), self._size, self._size)
            )
            self._depth_done = True
        return self._depth

    @property
    def instance_masks(self) -> InstanceMasks:
        if self._masks is None:
            seg = getattr(self._raw, "instance_segmentation_frame", None)
            seg = None if seg is None else resize_nearest(np.asarray(seg)[:, :, :3], self._size, self._size)
            self._masks = InstanceMasks(seg, self._raw.metadata.get("colors") or [], self._hidden)
        return self._masks

    @property
    def instance_detections2D(self) -> Detections2D:  # noqa: N802 - AI2-THOR's name
        return Detections2D(self.instance_masks)


class ThorMultiAgentEvent:
    """Per-agent events plus the acting agent's metadata (protocol ``MultiAgentEvent``)."""

    def __init__(self, events: list[ThorEvent], active: int) -> None:
        self.events = events
        self.active = active
        self.metadata = events[active].metadata

    @property
    def frame(self) -> np.ndarray:
        return self.events[self.active].frame


def convert_event(raw: Any, size: int, hidden: set[str] | None = None) -> ThorMultiAgentEvent:
    """An ai2thor Event or MultiAgentEvent as colman's multi-agent event.

    ai2thor's MultiAgentEvent keeps the acting agent's metadata as ``.metadata`` (``server.py:333``); a single
    ``Event`` has ``.events = [self]`` (``server.py``, end of ``Event.__init__``).
    """
    hidden = hidden or set()
    raw_events = list(getattr(raw, "events", None) or [raw])
    events = [ThorEvent(e, size, hidden) for e in raw_events]
    active = 0
    for i, e in enumerate(raw_events):
        if e.metadata is raw.metadata:
            active = i
            break
    else:
        agent_id = raw.metadata.get("agentId")
        if isinstance(agent_id, int) and 0 <= agent_id < len(events):
            active = agent_id
    return ThorMultiAgentEvent(events, active)


def with_result(
    event: ThorMultiAgentEvent, action: str, success: bool, error: str = "", action_return: Any = None
) -> ThorMultiAgentEvent:
    """The event of an emulated action: the acting agent's metadata reports that action and its outcome."""
    meta = dict(event.metadata)
    meta.update(lastAction=action, lastActionSuccess=bool(success), errorMessage=error, actionReturn=action_return)
    if not success and not meta.get("errorCode"):
        meta["errorCode"] = "ColmanEmulationFailed"
    elif success:
        meta["errorCode"] = ""
    event.events[event.active].metadata = meta
    event.metadata = meta
    return event
