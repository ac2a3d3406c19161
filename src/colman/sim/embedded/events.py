"""Events of the embedded controller: AI2-THOR-shaped, lazy, and frozen at the moment of the step.

An :class:`Event` keeps a :class:`~colman.sim.embedded.world.Snapshot` of the world (object table and agent
poses) and computes what is asked for on first access, then caches it: the id buffer and visibility (for
``metadata``), the RGB frame, depth, instance masks and 2D boxes. A step whose frame nobody reads costs no
rendering at all; reading an old event later still shows the world as it was at its step.

Treat arrays and metadata as read-only: the nested metadata dicts of an object (position, bounding box) are
shared between events for speed. ``frame`` and ``depth_frame`` are fresh copies per event.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from colman.sim.embedded.render import View
from colman.sim.embedded.world import AGENT_Y, CAMERA_HEIGHT, ObjectTable, Snapshot


def _object_counts(view: View, table: ObjectTable) -> np.ndarray:
    """Pixels of each object (by table order) in a view (views can be shared by tables: key by the table)."""
    key = ("n", table.full_key)
    n = view.memo.get(key)
    if n is None:
        ids = table.ids
        counts = view.counts
        n = np.zeros(len(ids), dtype=np.int64)
        ok = ids < len(counts)
        n[ok] = counts[ids[ok]]
        view.memo[key] = n
    return n


class InstanceMasks(Mapping[str, np.ndarray]):
    """objectId -> (H, W) bool mask, for the objects with at least one pixel; masks are made on first access."""

    def __init__(self, ids: np.ndarray, present: dict[str, int]) -> None:
        self._ids = ids
        self._present = present
        self._cache: dict[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        m = self._cache.get(key)
        if m is None:
            m = self._ids == self._present[key]
            self._cache[key] = m
        return m

    def __iter__(self) -> Iterator[str]:
        return iter(self._present)

    def __len__(self) -> int:
        return len(self._present)

    def __contains__(self, key: object) -> bool:
        return key in self._present


class Event:
    """What one agent sees and knows after a step (see :mod:`colman.sim.protocol`)."""

    def __init__(self, snap: Snapshot, agent: int, info: dict[str, Any]) -> None:
        self._snap = snap
        self._agent = agent
        self._info = info
        self._view: View | None = None
        self._hits: tuple | None = None
        self._metadata: dict[str, Any] | None = None
        self._frame: np.ndarray | None = None
        self._counts: dict[str, int] | None = None
        self._masks: InstanceMasks | None = None
        self._boxes: dict[str, tuple[int, int, int, int]] | None = None
        self.events = [self]

    # ---- the view -------------------------------------------------------------------------------------------
    def _get_view(self) -> View:
        if self._view is None:
            self._view, self._base, self._hits = self._snap.view_for(self._agent)
        return self._view

    @property
    def frame(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        if self._frame is None:
            view = self._get_view()
            if view.rgb is None:
                image = self._base.rgb.copy()  # type: ignore[union-attr]
                for rr, cc, rgb in self._hits:
                    image[rr, cc] = rgb
                view.rgb = image
                self._frame = image
            else:
                self._frame = view.rgb.copy()
        return self._frame

    @property
    def depth_frame(self) -> np.ndarray:
        """(H, W) float32 metres to the camera plane."""
        return self._get_view().depth.copy()

    @property
    def instance_segmentation_frame(self) -> np.ndarray:
        """(H, W) int16 buffer ids (see :mod:`colman.sim.embedded.world` for the layout)."""
        return self._get_view().ids

    @property
    def instance_counts(self) -> dict[str, int]:
        """objectId -> number of pixels it covers in this frame (only objects that are seen). colman extension."""
        if self._counts is None:
            view = self._get_view()
            t = self._snap.table
            c = view.memo.get(("counts", t.full_key))
            if c is None:
                n = _object_counts(view, t)
                c = view.memo[("counts", t.full_key)] = {t.objects[i].object_id: int(n[i]) for i in np.flatnonzero(n)}
            self._counts = c
        return self._counts

    @property
    def instance_masks(self) -> Mapping[str, np.ndarray]:
        if self._masks is None:
            t = self._snap.table
            present = {oid: int(t.ids[t.by_id[oid]]) for oid in self.instance_counts}
            self._masks = InstanceMasks(self._get_view().ids, present)
        return self._masks

    @property
    def instance_detections2D(self) -> Mapping[str, tuple[int, int, int, int]]:
        """objectId -> (x1, y1, x2, y2) = (col min, row min, col max, row max) of its mask, inclusive."""
        if self._boxes is None:
            ids = self._get_view().ids
            t = self._snap.table
            wanted = {int(t.ids[t.by_id[oid]]): oid for oid in self.instance_counts}
            flat = ids.ravel()
            order = np.argsort(flat, kind="stable")
            vals = flat[order]
            starts = np.flatnonzero(np.r_[True, vals[1:] != vals[:-1]])
            ends = np.r_[starts[1:], len(vals)]
            W = ids.shape[1]
            out: dict[str, tuple[int, int, int, int]] = {}
            for s0, s1 in zip(starts, ends, strict=True):
                oid = wanted.get(int(vals[s0]))
                if oid is None:
                    continue
                pix = order[s0:s1]
                r, c = pix // W, pix % W
                out[oid] = (int(c.min()), int(r.min()), int(c.max()), int(r.max()))
            self._boxes = out
        return self._boxes

    # ---- metadata -------------------------------------------------------------------------------------------
    @property
    def metadata(self) -> dict[str, Any]:
        if self._metadata is None:
            self._metadata = self._build_metadata()
        return self._metadata

    def _objects(self) -> list[dict[str, Any]]:
        """metadata["objects"]; shared (read-only) by the events of one episode that see the same cached view.

        The memo lives on the object table, so it goes when the table does (a new TV, a new scene) and the
        long-lived view cache never holds lists of dicts (which would also slow Python's garbage collector).
        """
        s = self._snap
        pose = s.poses[self._agent]
        view = self._get_view()
        shared = view is self._base
        memo = s.table.objects_memo
        key = (id(view), pose.key(), s.visibility_distance)
        objects = memo.get(key) if shared else None
        if objects is None:
            dist = s.distances(pose)
            visible = (_object_counts(view, s.table) > 0) & (dist <= s.visibility_distance)
            objects = [
                {**base, "visible": v, "distance": d}
                for base, v, d in zip(s.table.meta_base, visible.tolist(), dist.tolist(), strict=True)
            ]
            if shared and len(memo) < 4096:
                memo[key] = objects
                s.table.memo_keep.append(view)  # keep the view alive while its id is a key
        return objects

    def _build_metadata(self) -> dict[str, Any]:
        s = self._snap
        pose = s.poses[self._agent]
        objects = self._objects()
        agent = {
            "position": {"x": pose.x, "y": AGENT_Y, "z": pose.z},
            "rotation": {"x": 0.0, "y": pose.rotation, "z": 0.0},
            "cameraHorizon": pose.horizon,
            "isStanding": True,
        }
        md = dict(self._info)
        md.update(
            agent=agent,
            objects=objects,
            agentId=self._agent,
            screenWidth=s.camera.width,
            screenHeight=s.camera.height,
            fov=s.camera.fov,
            cameraPosition={"x": pose.x, "y": CAMERA_HEIGHT, "z": pose.z},
            sceneName=s.table.scene.name,
        )
        return md

    # ---- AI2-THOR conveniences ------------------------------------------------------------------------------
    def objects_by_type(self, object_type: str) -> list[dict[str, Any]]:
        return [o for o in self.metadata["objects"] if o["objectType"] == object_type]

    def get_object(self, object_id: str) -> dict[str, Any] | None:
        i = self._snap.table.index(object_id)
        return None if i is None else self.metadata["objects"][i]


class MultiAgentEvent:
    """One event per agent; ``metadata``, ``frame`` ... are those of the agent that acted."""

    def __init__(self, active: int, events: list[Event]) -> None:
        self.active_agent_id = active
        self.events = events

    @property
    def metadata(self) -> dict[str, Any]:
        return self.events[self.active_agent_id].metadata

    @property
    def frame(self) -> np.ndarray:
        return self.events[self.active_agent_id].frame

    @property
    def depth_frame(self) -> np.ndarray:
        return self.events[self.active_agent_id].depth_frame

    @property
    def instance_masks(self) -> Mapping[str, np.ndarray]:
        return self.events[self.active_agent_id].instance_masks

    @property
    def instance_detections2D(self) -> Mapping[str, tuple[int, int, int, int]]:
        return self.events[self.active_agent_id].instance_detections2D
