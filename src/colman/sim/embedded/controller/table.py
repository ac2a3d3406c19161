"""The objects present in a room at one moment (:class:`ObjectTable`), their ids and colours, their metadata entries.

Id buffer layout: 0 walls, 1 ceiling, 2 door, then agent bodies, heads and visors (4 each), then the
objects in the order they entered the room (``OBJ_BASE + k``). A table is immutable: an action that removes,
creates or moves an object makes a new one, which takes over the old one's static objects' metadata entries
(:mod:`colman.sim.embedded.controller.metadata`). :func:`entries_at` gives a table's entries at a position.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from colman.sim.embedded.controller.metadata import MAX_POSITIONS, StaticEntries, meta_base
from colman.sim.embedded.rendering.buffers import Palette, Parts, View
from colman.sim.embedded.rendering.render import ID_CEIL, ID_DOOR, ID_WALL
from colman.sim.embedded.rendering.shading import AGENT_COLOURS, CLASS_STYLE, FLOOR_PATTERNS, PANEL, PLAIN, WALL
from colman.sim.embedded.rooms.scene import Scene, SceneObject

MAX_AGENTS = 4
BODY_BASE, HEAD_BASE, VISOR_BASE = 3, 3 + MAX_AGENTS, 3 + 2 * MAX_AGENTS
OBJ_BASE = 3 + 3 * MAX_AGENTS


def object_parts(objects: list[SceneObject], ids: list[int]) -> Parts:
    boxes = [(b, i) for o, i in zip(objects, ids, strict=True) if o.object_type != "Floor" for b in o.parts]
    if not boxes:
        return Parts.empty()
    arr = np.asarray([b for b, _ in boxes], dtype=np.float32)
    return Parts(arr[:, :3].copy(), arr[:, 3:].copy(), np.asarray([i for _, i in boxes], dtype=np.int16))


def make_palette(scene: Scene, registry: list[SceneObject]) -> Palette:
    n = OBJ_BASE + len(registry)
    base = np.zeros((n, 3), np.float32)
    pat = np.zeros(n, np.int32)
    st = scene.style
    base[ID_WALL], pat[ID_WALL] = st.get("wallColour", (0.88, 0.86, 0.8)), WALL
    base[ID_CEIL], pat[ID_CEIL] = st.get("ceilingColour", (0.95, 0.95, 0.93)), PLAIN
    base[ID_DOOR], pat[ID_DOOR] = st.get("doorColour", (0.45, 0.3, 0.18)), PANEL
    for a in range(MAX_AGENTS):
        c = np.asarray(AGENT_COLOURS[a])
        base[BODY_BASE + a], base[HEAD_BASE + a], base[VISOR_BASE + a] = c, np.minimum(c * 1.25, 1.0), (0.05,) * 3
        pat[BODY_BASE + a] = pat[HEAD_BASE + a] = pat[VISOR_BASE + a] = PLAIN  # untextured (agent sprites rely on it)
    for k, o in enumerate(registry):
        rgb, p = CLASS_STYLE[o.object_type]
        if o.object_type == "Floor":
            rgb, p = st.get("floorColour", rgb), FLOOR_PATTERNS.get(st.get("floor", "planks"), p)
        base[OBJ_BASE + k] = np.asarray(rgb) * o.tint
        pat[OBJ_BASE + k] = p
    return Palette(np.clip(base, 0, 1), pat)


class ObjectTable:
    """The objects present in the room at one moment (immutable; a change makes a new table)."""

    def __init__(self, scene: Scene, registry: list[SceneObject], present: list[int], moving: frozenset[int]) -> None:
        self.scene = scene
        self.registry = registry
        self.present = present  # registry indices, in metadata order
        self.moving = moving  # registry indices drawn over the cache
        self.objects = [registry[k] for k in present]
        self.ids = np.array([OBJ_BASE + k for k in present], dtype=np.int64)
        static = [k for k in present if k not in moving]
        # what a static view's pixels depend on besides the camera and the pose: the room's shell and style, and each
        # static object's place, class and tint (colours); views are shared by every controller of the process
        # (process_views), so two rooms of one name but different contents must not meet under one key
        room = (scene.floor_rects, scene.wall_height, scene.structure, repr(sorted(scene.style.items())))
        content = tuple((k, registry[k].object_type, registry[k].tint, registry[k].parts) for k in static)
        self.static_key = f"{scene.name}:{hash((room, content))}"
        structure = Parts(np.asarray([b[:3] for b in scene.structure], np.float32).reshape(-1, 3),
                          np.asarray([b[3:] for b in scene.structure], np.float32).reshape(-1, 3),
                          np.full(len(scene.structure), ID_DOOR, np.int16))  # fmt: skip
        self.static_parts = Parts.concat(
            [structure, object_parts([registry[k] for k in static], [OBJ_BASE + k for k in static])]
        )
        mv = [k for k in present if k in moving]
        self.moving_parts = object_parts([registry[k] for k in mv], [OBJ_BASE + k for k in mv])
        self.moving_lohi64 = np.stack([self.moving_parts.lo, self.moving_parts.hi]).astype(np.float64)
        self.moving_circle: tuple[float, float, float] | None = None  # centre x, z and radius holding them
        if len(self.moving_parts):
            lo, hi = self.moving_parts.lo.min(axis=0).tolist(), self.moving_parts.hi.max(axis=0).tolist()
            cx, cz = (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2
            self.moving_circle = (cx, cz, math.hypot(hi[0] - lo[0], hi[2] - lo[2]) / 2 + 0.02)
        self.full_key = f"{self.static_key}+{hash(tuple((k, registry[k].parts) for k in mv))}"
        self.dist_cache: dict[tuple[float, float], np.ndarray] = {}
        self.layer_cache: dict[tuple, View] = {}  # static + moving objects, per pose (this table only)
        self.layer_bytes = 0  # of the layers that are not the static view itself
        self.layer_budget = 0  # bytes of layers kept (set by the controller: a quarter of its cacheMB)
        self.tv_memo: tuple | None = None  # (palette, content id, keep) of the moving objects (Snapshot.tv_sprite)
        self.objects_memo: dict[tuple, list] = {}  # metadata["objects"] lists of cached views (events.py)
        self.entries: dict[tuple, Entries] = {}  # per position: objects' metadata entries (entries_at, below)
        self.static_rows = [i for i, k in enumerate(present) if k not in moving]
        self.moving_rows = [i for i, k in enumerate(present) if k in moving]
        self.moving_last = self.static_rows == list(range(len(static)))
        self.static_of = [-1] * len(present)  # row -> index among the static rows (-1: a moving object)
        for j, r in enumerate(self.static_rows):
            self.static_of[r] = j
        # shared with the next table if it has the same static objects (see share_static)
        self.static_entries = StaticEntries(tuple(registry[k] for k in static))
        self.memo_keep: list[View] = []
        boxes = np.asarray([o.box for o in self.objects], dtype=float).reshape(-1, 6)
        self.footprints = boxes[:, [0, 2, 3, 5]]
        self.obstacles = np.asarray([o.footprint for o in self.objects if o.obstacle], dtype=float).reshape(-1, 4)
        self.by_id = {o.object_id: i for i, o in enumerate(self.objects)}
        self.object_ids = [o.object_id for o in self.objects]
        self.meta_base = [meta_base(o) for o in self.objects]

    def share_static(self, old: ObjectTable) -> None:
        """Take over ``old``'s static objects' metadata entries if this table has the same static objects."""
        if old.scene is self.scene and old.static_entries.objects == self.static_entries.objects:
            self.static_entries = old.static_entries

    def index(self, object_id: str) -> int | None:
        return self.by_id.get(object_id)

    def hidden_template(self) -> list[dict[str, Any]]:
        """Each object's entry as not visible at distance 0 (copied per position: a dict copy beats ``{**base}``)."""
        t = self.__dict__.get("_hidden")
        if t is None:
            t = self._hidden = [{**b, "visible": False, "distance": 0.0} for b in self.meta_base]
        return t


class Entries:
    """One table's entries at one position: ``hidden[i]``, ``shown[i]`` (None until made) per table row."""

    __slots__ = ("hidden", "shown", "static_shown")

    def __init__(self, hidden: list[dict], shown: list[dict | None], static_shown: list[dict | None]) -> None:
        self.hidden = hidden
        self.shown = shown
        self.static_shown = static_shown  # the shared list the static rows' visible entries also go to

    def shown_entry(self, table: ObjectTable, i: int) -> dict[str, Any]:
        """Row i's entry as visible, made (and shared with the static layout, for a static row) if new."""
        sh = self.shown[i]
        if sh is None:
            j = table.static_of[i]
            sh = self.static_shown[j] if j >= 0 else None
            if sh is None:
                sh = {**table.meta_base[i], "visible": True, "distance": self.hidden[i]["distance"]}
                if j >= 0:
                    self.static_shown[j] = sh
            self.shown[i] = sh
        return sh


def entries_at(table: ObjectTable, pos: tuple, dist: np.ndarray) -> Entries:
    """The entries of ``table``'s objects at ``pos`` = (x, z, visibility distance), ``dist`` by row."""
    e = table.entries.get(pos)
    if e is not None:
        return e
    template = table.hidden_template()
    d = dist.tolist()
    shared = table.static_entries.by_pos.get(pos)
    if shared is None:
        hidden_s = []
        for r in table.static_rows:
            x = template[r].copy()  # a dict copy beats {**base, ...}
            x["distance"] = d[r]
            hidden_s.append(x)
        shared = (hidden_s, [None] * len(hidden_s))
        if len(table.static_entries.by_pos) < MAX_POSITIONS:
            table.static_entries.by_pos[pos] = shared
    hidden_s, shown_s = shared
    moving = []
    for r in table.moving_rows:
        x = template[r].copy()
        x["distance"] = d[r]
        moving.append(x)
    if table.moving_last:  # the usual layout: the moving objects (the TV) after the others
        hidden = hidden_s + moving
        shown = shown_s + [None] * len(moving)
    else:
        hidden = [None] * len(template)
        shown = [None] * len(template)
        for j, r in enumerate(table.static_rows):
            hidden[r], shown[r] = hidden_s[j], shown_s[j]
        for x, r in zip(moving, table.moving_rows, strict=True):
            hidden[r] = x
    e = Entries(hidden, shown, shown_s)  # type: ignore[arg-type]
    if len(table.entries) < MAX_POSITIONS:
        table.entries[pos] = e
    return e
