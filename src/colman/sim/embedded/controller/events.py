"""Events of the embedded controller: AI2-THOR-shaped, lazy, and frozen at the moment of the step.

An :class:`Event` keeps a :class:`~colman.sim.embedded.controller.world.Snapshot` of the world (object table and agent
poses) and computes what is asked for on first access, then caches it: the id buffer and visibility (for
``metadata["objects"]``; the rest of the metadata needs no view), the RGB frame, depth, instance masks and 2D boxes. A step whose frame nobody reads costs no
rendering at all; reading an old event later still shows the world as it was at its step.

Treat arrays and metadata as read-only: the nested metadata dicts of an object (position, bounding box) are
shared between events for speed. ``frame`` and ``depth_frame`` are fresh copies per event.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from functools import partial
from typing import Any

import numpy as np

from colman.sim.embedded.controller.table import OBJ_BASE, ObjectTable, entries_at
from colman.sim.embedded.controller.world import AGENT_Y, CAMERA_HEIGHT, Snapshot
from colman.sim.embedded.rendering.buffers import View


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


def _boxes(ids: np.ndarray, present: dict[str, int]) -> dict[str, tuple[int, int, int, int]]:
    """Mask bounding boxes of the present objects (objectId -> buffer id), in buffer id order, without a sort.

    One histogram of (id, row) and one of (id, column) pairs say which rows and columns each id occupies;
    the first and last of each are the box.
    """
    if not present:
        return {}
    H, W = ids.shape
    flat = ids.ravel().astype(np.intp)
    n = int(flat.max()) + 1
    rows, cols = _grid(H, W)
    by_row = np.bincount(flat * H + rows, minlength=n * H).reshape(n, H)
    by_col = np.bincount(flat * W + cols, minlength=n * W).reshape(n, W)
    order = sorted(present.items(), key=lambda kv: kv[1])
    want = np.array([b for _, b in order], dtype=np.intp)
    r, c = by_row[want] > 0, by_col[want] > 0
    r0, r1 = r.argmax(axis=1), H - 1 - r[:, ::-1].argmax(axis=1)
    c0, c1 = c.argmax(axis=1), W - 1 - c[:, ::-1].argmax(axis=1)
    boxes = zip(c0.tolist(), r0.tolist(), c1.tolist(), r1.tolist(), strict=True)
    return {oid: box for (oid, _), box in zip(order, boxes, strict=True)}


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _grid(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column index of every pixel, flat (H * W,), made once per size."""
    g = _GRIDS.get((H, W))
    if g is None:
        g = _GRIDS[(H, W)] = np.divmod(np.arange(H * W, dtype=np.intp), W)
    return g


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


class Metadata(dict):
    """An event's metadata: a plain ``dict`` whose ``"objects"`` list is made when first used.

    The objects' ``visible`` flags need the agent's view, so a step whose metadata is read only for
    ``lastActionSuccess`` or the agent's pose (what a task reads of the acting agent's event) renders nothing.
    Any use that can see ``"objects"`` (indexing or ``get`` of that key, iteration, ``len``, ``items``, ``==``,
    ``json.dumps``, ``dict(md)``, pickling, copying) makes it first, so the dict always looks complete; ``get``
    of another key and ``"objects" in md`` do not need it.
    """

    __slots__ = ("_make",)

    def __init__(self, items: dict[str, Any], make: Any) -> None:
        super().__init__(items)
        self._make = make

    def _full(self) -> Metadata:
        make = self._make
        if make is not None:
            self._make = None
            dict.__setitem__(self, "objects", make())
        return self

    def __missing__(self, key: str) -> Any:
        if key == "objects" and self._make is not None:
            return dict.__getitem__(self._full(), key)
        raise KeyError(key)

    def __setitem__(self, key: str, value: Any) -> None:
        if key == "objects":
            self._make = None
        dict.__setitem__(self, key, value)

    def get(self, key: str, default: Any = None) -> Any:
        if key == "objects":
            self._full()
        return dict.get(self, key, default)

    def __contains__(self, key: object) -> bool:
        return (key == "objects" and self._make is not None) or dict.__contains__(self, key)

    def __reduce__(self) -> tuple:
        return (dict, (dict.copy(self._full()),))  # pickles and copies as the plain dict it stands for


def _completing(name: str) -> Any:
    method = getattr(dict, name)

    def call(self: Metadata, *args: Any, **kwargs: Any) -> Any:
        return method(self._full(), *args, **kwargs)

    call.__name__ = name
    call.__doc__ = method.__doc__
    return call


for _name in ("__iter__", "__reversed__", "__len__", "keys", "values", "items", "copy",
              "__repr__", "__eq__", "__ne__", "__or__", "__ror__", "__ior__", "pop", "popitem", "setdefault",
              "update", "__delitem__", "clear"):  # fmt: skip
    setattr(Metadata, _name, _completing(_name))


class Event:
    """What one agent sees and knows after a step (see :mod:`colman.sim.protocol`)."""

    # two per controller step: slots make them quicker to make (and weakref-able, as before)
    __slots__ = ("_snap", "_agent", "_info", "_view", "_base", "_hits", "_metadata", "_frame", "_counts", "_masks",
                 "_boxes", "_seen", "__weakref__")  # fmt: skip

    def __init__(self, snap: Snapshot, agent: int, info: dict[str, Any]) -> None:
        self._snap = snap
        self._agent = agent
        self._info = info
        self._view: View | None = None
        self._base: View | None = None
        self._hits: tuple | None = None
        self._metadata: dict[str, Any] | None = None
        self._frame: np.ndarray | None = None
        self._counts: dict[str, int] | None = None
        self._masks: InstanceMasks | None = None
        self._boxes: dict[str, tuple[int, int, int, int]] | None = None
        self._seen: tuple[str, bool] | None = None  # the last object_visible question and its answer

    @property
    def events(self) -> list[Event]:
        """``[self]``, as AI2-THOR's single-agent event has (made on use: an attribute would be a reference cycle,
        and every event would then wait for the garbage collector instead of going when it is dropped)."""
        return [self]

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
                # built from the cached view and the pasted pixels, not kept on the view: each event owns its frame
                image = self._base.rgb.copy()  # type: ignore[union-attr]
                flat = image.reshape(-1, 3)
                for ff, rgb in self._hits:
                    flat[ff] = rgb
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
        """(H, W) int16 buffer ids (see :mod:`colman.sim.embedded.controller.table` for the layout)."""
        return self._get_view().ids

    @property
    def instance_counts(self) -> dict[str, int]:
        """objectId -> number of pixels it covers in this frame (only objects that are seen). colman extension."""
        if self._counts is None:
            self._counts = self._present()[0]
        return self._counts

    def _present(self) -> tuple[dict[str, int], dict[str, int]]:
        """(objectId -> pixels, objectId -> buffer id) of the objects in view, in table order; memoised per view."""
        view = self._get_view()
        t = self._snap.table
        key = ("counts", t.full_key)
        hit = view.memo.get(key)
        if hit is None:
            n = _object_counts(view, t)
            nz = np.flatnonzero(n)
            oids = [t.object_ids[i] for i in nz.tolist()]
            hit = view.memo[key] = (
                dict(zip(oids, n[nz].tolist(), strict=True)),
                dict(zip(oids, t.ids[nz].tolist(), strict=True)),
            )
        return hit

    @property
    def instance_masks(self) -> Mapping[str, np.ndarray]:
        if self._masks is None:
            self._masks = InstanceMasks(self._get_view().ids, self._present()[1])
        return self._masks

    @property
    def instance_detections2D(self) -> Mapping[str, tuple[int, int, int, int]]:
        """objectId -> (x1, y1, x2, y2) = (col min, row min, col max, row max) of its mask, inclusive."""
        if self._boxes is None:
            view = self._get_view()
            key = ("boxes", self._snap.table.full_key)
            boxes = view.memo.get(key)
            if boxes is None:
                boxes = view.memo[key] = _boxes(view.ids, self._present()[1])
            self._boxes = boxes
        return self._boxes

    def object_visible(self, object_id: str) -> bool:
        """What ``metadata["objects"]`` says of ``object_id``'s ``visible`` (False if it lists no such object),
        without making the objects list: the same rule (a pixel in this view and ``distance <=
        visibilityDistance``) read from the view's pixel counts and the distance row. colman extension.

        Once the list is made (or replaced), the answer is read from it, so the two never disagree.
        """
        md = self._metadata
        if md is not None and dict.__contains__(md, "objects"):
            return _listed_visible(md["objects"], object_id, self._snap.table.index(object_id))
        seen = self._seen
        if seen is not None and seen[0] == object_id:  # a task asks of its target a few times per event
            return seen[1]
        s = self._snap
        t = s.table
        i = t.by_id.get(object_id)
        if i is None:
            return False
        counts = self._get_view().counts
        b = OBJ_BASE + t.present[i]  # its buffer id (= t.ids[i])
        v = bool(b < len(counts) and counts[b] and s.distances(s.poses[self._agent])[i] <= s.visibility_distance)
        self._seen = (object_id, v)
        return v

    # ---- metadata -------------------------------------------------------------------------------------------
    @property
    def metadata(self) -> dict[str, Any]:
        if self._metadata is None:
            self._metadata = self._build_metadata()
        return self._metadata

    def _build_metadata(self) -> dict[str, Any]:
        s = self._snap
        pose = s.poses[self._agent]
        agent = {
            "position": {"x": pose.x, "y": AGENT_Y, "z": pose.z},
            "rotation": {"x": 0.0, "y": pose.rotation, "z": 0.0},
            "cameraHorizon": pose.horizon,
            "isStanding": True,
        }
        md = Metadata(self._info, partial(_objects, s, self._agent))  # not a bound method: no cycle
        dict.update(
            md,
            agent=agent,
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


def _listed_visible(objects: list[dict[str, Any]], object_id: str, i: int | None) -> bool:
    """``visible`` of ``object_id``'s entry in an objects list (row ``i`` of the table first), False if absent."""
    if i is not None and i < len(objects) and objects[i]["objectId"] == object_id:
        return bool(objects[i]["visible"])
    return next((bool(o["visible"]) for o in objects if o["objectId"] == object_id), False)


def _objects(s: Snapshot, agent: int) -> list[dict[str, Any]]:
    """metadata["objects"] of ``agent``'s event: a choice per object between its entries at this position (see
    metadata.py).

    Lists of cached views are also memoised by view and pose, so events that see the same cached view
    share one list. The memos live on the object table, so they go when the table does (a new TV, a new
    scene) and the long-lived view cache never holds lists of dicts (which would also slow Python's
    garbage collector). Takes the snapshot, not the event, so that the metadata does not refer back to
    its event.
    """
    pose = s.poses[agent]
    view, base, _ = s.view_for(agent)
    shared = view is base
    table = s.table
    vd = s.visibility_distance
    if shared:
        fast = (id(view), pose.key(), vd)
        objects = table.objects_memo.get(fast)
        if objects is not None:
            return objects
    dist = s.distances(pose)
    e = entries_at(table, (pose.x, pose.z, vd), dist)
    visible = (_object_counts(view, table) > 0) & (dist <= vd)
    vis = visible.tolist()
    shown = e.shown
    for i in np.flatnonzero(visible).tolist():
        if shown[i] is None:
            e.shown_entry(table, i)
    objects = [sh if v else hd for hd, sh, v in zip(e.hidden, shown, vis, strict=True)]
    if shared and len(table.objects_memo) < 8192 and s.cache.max_bytes > 0:  # cacheMB=0: keep no views alive
        table.objects_memo[fast] = objects
        table.memo_keep.append(view)  # keep the view alive while its id is a key
    return objects  # type: ignore[return-value]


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
