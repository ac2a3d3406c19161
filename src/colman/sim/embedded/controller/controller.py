"""``EmbeddedController``: the AI2-THOR-shaped controller of the embedded simulator.

It speaks the subset of ``ai2thor.controller.Controller`` in :mod:`colman.sim.protocol`:
``reset(scene)``, ``step(action=..., agentId=..., **args)`` returning a :class:`MultiAgentEvent`,
``last_event``, ``stop()``. A failed action never raises: ``lastActionSuccess`` is False and
``errorMessage`` says why (also for an unknown action or a bad argument, as AI2-THOR does); misuse of the
constructor raises a :class:`~colman.errors.ConfigError`. Agents live on the ``gridSize`` grid; they block
each other (unless ``allowAgentsToIntersect``) and see each other's bodies (unless ``makeAgentsVisible`` is
False). Object actions (remove, place, visible-from, teleport) are in :mod:`colman.sim.embedded.controller.actions`.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from functools import partial
from typing import Any

import numpy as np

from colman.errors import ConfigError
from colman.sim.embedded.controller import actions
from colman.sim.embedded.controller.events import Event, MultiAgentEvent
from colman.sim.embedded.controller.metadata import MOVING_TYPES
from colman.sim.embedded.controller.table import MAX_AGENTS, OBJ_BASE, ObjectTable, make_palette
from colman.sim.embedded.controller.world import AGENT_Y, Pose, Snapshot
from colman.sim.embedded.geometry import AGENT_BLOCK_DISTANCE, components, free_cells, free_points, yaw_vectors
from colman.sim.embedded.rendering.camera import Camera
from colman.sim.embedded.rendering.render import Renderer
from colman.sim.embedded.rendering.views import ViewCache, process_views
from colman.sim.embedded.rng import StableRandom
from colman.sim.embedded.rooms.catalogue import load_scene
from colman.sim.embedded.rooms.scene import Scene

#: Constructor / reset settings (AI2-THOR names) and their defaults.
SETTINGS: dict[str, Any] = {
    "agentCount": 2,
    "gridSize": 0.25,
    "width": 84,
    "height": 84,
    "fieldOfView": 90.0,
    "visibilityDistance": 1.25,
    "rotateStepDegrees": 90.0,
    "horizon": 0.0,
    "makeAgentsVisible": True,
    "allowAgentsToIntersect": False,
    "cacheMB": 256,
}
ALIASES = {"cameraHorizon": "horizon", "visible_agents": "makeAgentsVisible", "fov": "fieldOfView"}
#: AI2-THOR settings that mean nothing here and are accepted so THOR-style code runs unchanged.
IGNORED = frozenset({"quality", "platform", "headless", "renderDepthImage", "renderInstanceSegmentation",
                     "renderSemanticSegmentation", "renderNormalsImage", "renderImage", "snapToGrid", "fastActionEmit",
                     "server_timeout", "server_start_timeout", "x_display", "local_executable_path", "commit_id",
                     "continuous", "agentMode", "gpu_device", "server_class", "branch", "local_build",
                     "start_unity", "include_private_scenes"})  # fmt: skip
HORIZON_RANGE = (-30.0, 60.0)

MOVES = {"MoveAhead": 0.0, "MoveRight": 90.0, "MoveBack": 180.0, "MoveLeft": 270.0}


class EmbeddedController:
    """The embedded simulator. ``EmbeddedController(scene="FloorPlan201", agentCount=2, width=84, height=84)``."""

    def __init__(self, scene: str | Scene | None = None, seed: int | None = None, **settings: Any) -> None:
        self.settings = dict(SETTINGS)
        self._configure(settings)
        self._take_cache()
        self._last: MultiAgentEvent | None = None
        self._snap: Snapshot | None = None
        self._areas: dict[tuple, tuple] = {}
        self.scene: Scene | None = None
        if scene is not None:
            self.reset(scene, seed=seed)

    # ---- settings -------------------------------------------------------------------------------------------
    def _configure(self, settings: Mapping[str, Any]) -> None:
        for key, value in settings.items():
            key = ALIASES.get(key, key)
            if key in IGNORED:
                continue
            if key not in SETTINGS:
                raise ConfigError(f"EmbeddedController got an unknown setting {key!r}; accepted: "
                                  f"{', '.join(sorted(SETTINGS))} (and AI2-THOR's rendering flags)")  # fmt: skip
            default = SETTINGS[key]
            try:
                value = type(default)(value) if not isinstance(default, bool) else value
            except (TypeError, ValueError):
                raise ConfigError(
                    f"EmbeddedController setting {key}={value!r} must be a {type(default).__name__}"
                ) from None
            if isinstance(default, bool) and not isinstance(value, bool):
                raise ConfigError(f"EmbeddedController setting {key}={value!r} must be true or false")
            self.settings[key] = value
        s = self.settings
        checks = [
            (1 <= s["agentCount"] <= MAX_AGENTS, f"agentCount must be 1-{MAX_AGENTS}"),
            (0.05 <= s["gridSize"] <= 1.0, "gridSize must be 0.05-1.0 metres"),
            (8 <= s["width"] <= 2048 and 8 <= s["height"] <= 2048, "width and height must be 8-2048 pixels"),
            (10.0 <= s["fieldOfView"] <= 170.0, "fieldOfView must be 10-170 degrees"),
            (s["visibilityDistance"] > 0, "visibilityDistance must be positive"),
            (0 < s["rotateStepDegrees"] <= 180, "rotateStepDegrees must be in (0, 180]"),
            (HORIZON_RANGE[0] <= s["horizon"] <= HORIZON_RANGE[1], "horizon must be -30 to 60 degrees"),
            (s["cacheMB"] >= 0, "cacheMB must be >= 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(f"EmbeddedController: {msg}")
        self.camera = Camera(s["width"], s["height"], s["fieldOfView"])
        self.grid = s["gridSize"]

    # ---- loading a scene ------------------------------------------------------------------------------------
    def reset(self, scene: str | Scene | None = None, seed: int | None = None, **settings: Any) -> MultiAgentEvent:
        """Load a scene (a name such as FloorPlan201, or a :class:`Scene`) and put the agents on free cells."""
        if settings:
            self._configure(settings)
            if "cacheMB" in settings:
                self._give_cache()
                self._take_cache()
        if scene is None:
            if self.scene is None:
                raise ConfigError("EmbeddedController.reset needs a scene name such as FloorPlan201")
            scene = self.scene
        self.scene = scene if isinstance(scene, Scene) else load_scene(scene)
        self.registry = list(self.scene.objects)
        moving = frozenset(k for k, o in enumerate(self.registry) if o.object_type in MOVING_TYPES)
        self.set_table(ObjectTable(self.scene, self.registry, list(range(len(self.registry))), moving))
        self.rng = StableRandom(f"{self.scene.name}/episode/{seed}")
        cells = self.reachable_cells()
        picks = self.rng.shuffled(cells)[: self.settings["agentCount"]]
        if len(picks) < self.settings["agentCount"]:
            raise ConfigError(f"scene {self.scene.name} has room for only {len(picks)} agents")
        h = self.settings["horizon"]
        self.poses = [Pose(i * self.grid, j * self.grid, self.rng.choice((0.0, 90.0, 180.0, 270.0)), h)
                      for i, j in picks]  # fmt: skip
        self.infos = [self._info("Initialize", True, "", None) for _ in self.poses]
        return self._emit(0)

    def set_table(self, table: ObjectTable) -> None:
        """Make ``table`` the objects present (at a reset, and after an object action changed them)."""
        old = getattr(self, "table", None)
        if old is not None:
            table.share_static(old)
        self.table = table
        table.layer_budget = self._cache_bytes // 4
        if (
            old is None
            or old.obstacles.shape != table.obstacles.shape
            or not np.array_equal(old.obstacles, table.obstacles)
        ):
            self._reach: set[tuple[int, int]] | None = None
        palette_size = OBJ_BASE + len(self.registry)
        r = getattr(self, "renderer", None)
        if r is None or r.scene_name != self.scene.name or len(r.palette.base) != palette_size or r.cam != self.camera:  # type: ignore[union-attr]
            floor_id = OBJ_BASE + next(k for k, o in enumerate(self.registry) if o.object_type == "Floor")
            self.renderer = Renderer(self.camera, np.asarray(self.scene.floor_rects), self.scene.wall_height, floor_id,
                                     make_palette(self.scene, self.registry))  # type: ignore[arg-type]  # fmt: skip
            self.renderer.scene_name = self.scene.name  # type: ignore[attr-defined]

    # ---- reachability ---------------------------------------------------------------------------------------
    def reachable_cells(self) -> list[tuple[int, int]]:
        """Grid cells (i, j) of the largest connected free area (walls, furniture; not agents), sorted."""
        if self._reach is None:
            self._reach, self._reach_sorted = self.free_area(self.table.obstacles)
        return self._reach_sorted

    def free_area(self, obstacles: np.ndarray) -> tuple[set[tuple[int, int]], list[tuple[int, int]]]:
        """The largest connected free area (and its cells sorted) with these obstacle footprints, memoised.

        Episodes remove and place TVs, so the same few obstacle sets recur (the room without a TV, the room
        with the TV on a cell seen before): each is solved once per controller.
        """
        scene = self.scene
        key = (id(scene), scene.name, self.grid, obstacles.shape, obstacles.tobytes())  # type: ignore[union-attr]
        hit = self._areas.get(key)
        if hit is None or hit[0] is not scene:
            cells = free_cells(np.asarray(scene.floor_rects), scene.walls, obstacles, self.grid)  # type: ignore[union-attr]
            comps = components(cells)
            area = comps[0] if comps else set()
            if len(self._areas) >= 512:
                self._areas.clear()
            hit = self._areas[key] = (scene, area, sorted(area))
        return hit[1], hit[2]

    def reachable_positions(self) -> list[dict[str, float]]:
        g = self.grid
        return [{"x": round(i * g, 6), "y": AGENT_Y, "z": round(j * g, 6)} for i, j in self.reachable_cells()]

    def _free(self, x: float, z: float, agent: int | None, force: bool = False) -> str:
        """'' if an agent can stand at (x, z), else the reason."""
        if not force:
            g = self.grid
            i, j = round(x / g), round(z / g)
            if abs(x - i * g) < 1e-6 and abs(z - j * g) < 1e-6:
                self.reachable_cells()
                if (i, j) not in self._reach:  # type: ignore[operator]
                    return f"position ({x:.2f}, {z:.2f}) is blocked by a wall or furniture"
            elif not free_points(np.array([x]), np.array([z]), np.asarray(self.scene.floor_rects), self.scene.walls,  # type: ignore[union-attr]
                                 self.table.obstacles)[0]:  # fmt: skip
                return f"position ({x:.2f}, {z:.2f}) is blocked by a wall or furniture"
        if not self.settings["allowAgentsToIntersect"]:
            for k, p in enumerate(self.poses):
                if k != agent and math.hypot(p.x - x, p.z - z) < AGENT_BLOCK_DISTANCE:
                    return f"position ({x:.2f}, {z:.2f}) is blocked by agent {k}"
        return ""

    # ---- stepping -------------------------------------------------------------------------------------------
    @property
    def last_event(self) -> MultiAgentEvent:
        """The event of the last reset or step (None before the first reset, as in AI2-THOR)."""
        return self._last  # type: ignore[return-value]

    def stop(self) -> None:
        """Give the view cache's share back (the process's cache keeps what other controllers still use)."""
        self._give_cache()

    def _take_cache(self) -> None:
        """This controller's share of the process's view cache (views.process_views): ``cacheMB`` megabytes."""
        self._cache_bytes = int(self.settings["cacheMB"]) * 2**20
        self.cache, self._release = process_views(self._cache_bytes, self)

    def _give_cache(self) -> None:
        self._release()
        # a stopped controller still works, rendering every view (it keeps nothing alive)
        self.cache, self._release, self._cache_bytes = ViewCache(0), lambda: None, 0
        if getattr(self, "table", None) is not None:
            self.table.layer_budget = 0

    def _info(self, action: str, ok: bool, error: str, ret: Any) -> dict[str, Any]:
        return {"lastAction": action, "lastActionSuccess": ok, "errorMessage": error, "actionReturn": ret}

    def _emit(self, agent: int) -> MultiAgentEvent:
        # A step that moved nobody (Pass, a failed move, a query) leaves the world as it was: the events share the
        # last step's snapshot, and so its views (the poses are the same objects, the table and settings too).
        snap = self._snap
        poses = self.poses
        s = self.settings
        if (
            snap is None
            or snap.table is not self.table
            or snap.renderer is not self.renderer
            or snap.camera is not self.camera
            or snap.cache is not self.cache
            or snap.visible_agents is not s["makeAgentsVisible"]
            or snap.visibility_distance != s["visibilityDistance"]
            or len(snap.poses) != len(poses)
            or not all(map(operator.is_, snap.poses, poses))
        ):
            snap = self._snap = Snapshot(self.renderer, self.camera, self.cache, self.table, tuple(poses),
                                         s["makeAgentsVisible"], s["visibilityDistance"])  # fmt: skip
        infos = self.infos
        self._last = MultiAgentEvent(agent, [Event(snap, k, infos[k]) for k in range(len(poses))])
        return self._last

    def step(self, action: str | Mapping[str, Any] | None = None, **kwargs: Any) -> MultiAgentEvent:
        """Run one action of one agent (``agentId``, default 0) and return every agent's event."""
        if self.scene is None:
            raise ConfigError("EmbeddedController.step before reset(scene); load a scene first")
        if isinstance(action, str) or action is None:  # the usual call: no copy (kwargs is a fresh dict)
            args = kwargs
            name = args.pop("action", action)  # a keyword ``action`` wins, as it did through dict.update
        else:
            args = dict(action) if isinstance(action, Mapping) else {"action": action}
            args.update(kwargs)
            name = args.pop("action", None)
        name = str(name)
        agent = args.pop("agentId", 0)
        if args and not IGNORED.isdisjoint(args):
            for k in IGNORED.intersection(args):
                del args[k]
        if not isinstance(agent, int) or not 0 <= agent < len(self.poses):
            self.infos[0] = self._info(name, False, f"agentId {agent!r} is not an agent of this scene "
                                       f"(0-{len(self.poses) - 1})", None)  # fmt: skip
            return self._emit(0)
        try:
            ret = self._dispatch(name, agent, args)
            self.infos[agent] = {"lastAction": name, "lastActionSuccess": True, "errorMessage": "", "actionReturn": ret}
        except actions.ActionFailed as exc:
            self.infos[agent] = self._info(name, False, str(exc), None)
        return self._emit(agent)

    def _dispatch(self, name: str, agent: int, args: dict[str, Any]) -> Any:
        handler = HANDLERS.get(name)
        if handler is None:
            raise actions.ActionFailed(f"Invalid action: {name!r} is not an action of the embedded simulator "
                                       f"(known: {', '.join(sorted(HANDLERS))})")  # fmt: skip
        fn, allowed = handler
        bad = sorted(set(args) - set(allowed)) if args else None
        if bad:
            raise actions.ActionFailed(f"{name} got unknown argument(s) {', '.join(bad)}; it takes "
                                       f"{', '.join(allowed) or 'none'}")  # fmt: skip
        return fn(self, agent, **args)

    # ---- agent actions --------------------------------------------------------------------------------------
    def _move(
        self, agent: int, direction: float, moveMagnitude: float | None = None, forceAction: bool = False
    ) -> None:
        p = self.poses[agent]
        m = self.grid if moveMagnitude is None else actions.number("moveMagnitude", moveMagnitude)
        (fx, fz), _ = yaw_vectors(p.rotation + direction)
        x, z = round(p.x + fx * m, 6), round(p.z + fz * m, 6)
        why = self._free(x, z, agent)
        if why:
            raise actions.ActionFailed(why)
        self.poses[agent] = Pose(x, z, p.rotation, p.horizon)

    def _rotate(self, agent: int, sign: float, degrees: float | None = None) -> None:
        p = self.poses[agent]
        d = self.settings["rotateStepDegrees"] if degrees is None else actions.number("degrees", degrees)
        self.poses[agent] = Pose(p.x, p.z, round((p.rotation + sign * d) % 360.0, 6) % 360.0, p.horizon)

    def _look(self, agent: int, sign: float, degrees: float = 30.0) -> None:
        p = self.poses[agent]
        h = p.horizon + sign * actions.number("degrees", degrees)
        if not HORIZON_RANGE[0] - 1e-9 <= h <= HORIZON_RANGE[1] + 1e-9:
            raise actions.ActionFailed(f"horizon {h:g} is outside {HORIZON_RANGE[0]:g}..{HORIZON_RANGE[1]:g} degrees")
        self.poses[agent] = Pose(p.x, p.z, p.rotation, h)

    def _teleport(self, agent: int, position: Any = None, rotation: Any = None, horizon: Any = None,
                  standing: Any = True, forceAction: bool = False, x: Any = None, y: Any = None,
                  z: Any = None) -> None:  # fmt: skip
        p = self.poses[agent]
        if position is not None:
            pos = actions.xyz("position", position)
            nx, nz = pos[0], pos[2]
        elif x is not None or z is not None:
            nx = actions.number("x", x if x is not None else p.x)
            nz = actions.number("z", z if z is not None else p.z)
        else:
            nx, nz = p.x, p.z
        yaw = p.rotation if rotation is None else actions.yaw("rotation", rotation) % 360.0
        h = p.horizon if horizon is None else actions.number("horizon", horizon)
        if not HORIZON_RANGE[0] <= h <= HORIZON_RANGE[1]:
            raise actions.ActionFailed(f"horizon {h:g} is outside {HORIZON_RANGE[0]:g}..{HORIZON_RANGE[1]:g} degrees")
        if standing is not True:
            raise actions.ActionFailed("the embedded agents can only stand (standing=True)")
        why = self._free(nx, nz, agent, force=bool(forceAction))
        if why:
            raise actions.ActionFailed(f"cannot teleport there: {why}")
        self.poses[agent] = Pose(float(nx), float(nz), float(yaw), float(h))


_MOVE_ARGS = ("moveMagnitude", "forceAction")
_TELEPORT_ARGS = ("position", "rotation", "horizon", "standing", "forceAction", "x", "y", "z")
# partials, not lambdas: each agent step calls one, and a lambda's extra frame and keyword dict are its cost
HANDLERS: dict[str, tuple[Any, tuple[str, ...]]] = {
    "Pass": (lambda c, a: None, ()),
    "Done": (lambda c, a: None, ()),
    **{name: (partial(EmbeddedController._move, direction=d), _MOVE_ARGS) for name, d in MOVES.items()},
    "RotateRight": (partial(EmbeddedController._rotate, sign=1.0), ("degrees",)),
    "RotateLeft": (partial(EmbeddedController._rotate, sign=-1.0), ("degrees",)),
    "LookDown": (partial(EmbeddedController._look, sign=1.0), ("degrees",)),
    "LookUp": (partial(EmbeddedController._look, sign=-1.0), ("degrees",)),
    "TeleportFull": (EmbeddedController._teleport, _TELEPORT_ARGS),
    "Teleport": (EmbeddedController._teleport, _TELEPORT_ARGS),
    "GetReachablePositions": (lambda c, a: c.reachable_positions(), ()),
    **actions.OBJECT_ACTIONS,
}
