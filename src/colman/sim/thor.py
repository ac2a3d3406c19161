"""``--backend ai2thor``: the real ``ai2thor`` 5.x Controller behind colman's backend protocol.

Entry point: :func:`make_backend` ``(cfg, **overrides)`` (or :class:`ThorBackend` ``(cfg)``), which
``colman.sim.make_backend`` imports lazily for ``backend="ai2thor"``, so ``import colman`` never needs ai2thor.

What it does on top of ai2thor:

- finds the build locally and checks the platform before starting anything (``thor_start``): without a build it
  fails in well under a second with one line naming every missing piece, and never touches the network;
- starts the Controller under a deadline (``thor_start.start_controller``): a binary that never connects is
  killed after ``--thor-start-timeout`` seconds instead of hanging colman;
- probes once which of Cordial Sync's custom actions the build has and emulates the missing ones with stock
  actions (``thor_emulate``);
- hands out events in the protocol's shape, frames resized to ``--size`` (``thor_events``).

Initialize parameters follow the COLMAN code and Cordial Sync's: agentCount, gridSize, visibilityDistance,
fieldOfView, rotateStepDegrees, makeAgentsVisible, instance segmentation on, depth off, and snapToGrid where the
turn step allows it (:func:`snap_to_grid`); their ``allowAgentsToIntersect`` is not sent (the COLMAN code found it
invalid in newer builds), so agents block each other, as in the embedded simulator.

A Unity process that dies is noticed at once (``thor_server``): the step raises :class:`BackendError` naming the
exit status, and the backend refuses every later call instead of handing out stale events.
"""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Mapping
from typing import Any

from colman.config.sim import SimConfig
from colman.errors import BackendError
from colman.sim import thor_emulate
from colman.sim.thor_events import ThorMultiAgentEvent, convert_event, with_result
from colman.sim.thor_server import cleanup, describe_exit, in_chain, refusal, unity_exit
from colman.sim.thor_start import (
    STEP_TIMEOUT_S,
    ThorBuild,
    check_requirements,
    logs_hint,
    resolve_build,
    start_controller,
)

#: The scene loaded at start (a FurnLift living room; ai2thor would otherwise load a kitchen first).
START_SCENE = "FloorPlan201"
#: errorCodes for which ai2thor raises ValueError after storing Unity's answer (controller.py step): the action was
#: refused, Unity is fine. Every other exception from a step means the connection or the process failed.
ACTION_FAILURE_CODES = frozenset({"InvalidAction", "MissingArguments", "AmbiguousAction", "InvalidArgument"})


def snap_to_grid(rotate_step: float) -> bool:
    """Whether Initialize may get ``snapToGrid=True`` with this turn step.

    AI2-THOR 5's Initialize refuses snapToGrid with any rotateStepDegrees but 90, 180, 270 or a multiple of 360
    (``ValidRotateStepDegreesWithSnapToGrid`` in its Unity code), and snapToGrid defaults to True there
    (``ServerAction.snapToGrid``), so other steps (collection's 30) must send False explicitly. Collection
    poses do not need it: they are teleports to ``GetReachablePositions`` points and turns, never moves.
    """
    step = float(rotate_step)
    return step in (90.0, 180.0, 270.0) or step % 360.0 == 0.0


def controller_kwargs(cfg: SimConfig, scene: str = START_SCENE) -> dict[str, Any]:
    """``Controller(...)`` arguments for a config: window and platform settings plus Unity Initialize parameters.

    Unity renders at ``--thor-render-size`` (or ``--size`` when that is larger: frames are never upsampled).
    """
    render = max(cfg.thor_render_size, cfg.size)
    kwargs: dict[str, Any] = {
        "scene": scene,
        "width": render,
        "height": render,
        "quality": cfg.thor_quality,
        # Unity Initialize parameters (every extra Controller kwarg goes to Initialize, controller.py:372):
        "agentCount": cfg.agents,
        "gridSize": cfg.grid_size,
        "visibilityDistance": cfg.visibility_distance,
        "fieldOfView": cfg.fov,
        "rotateStepDegrees": float(cfg.rotate_step),
        "snapToGrid": snap_to_grid(cfg.rotate_step),
        "makeAgentsVisible": bool(getattr(cfg, "visible_agents", True)),
        "renderInstanceSegmentation": True,
        "renderDepthImage": False,
    }
    if cfg.thor_platform == "x11" and cfg.thor_x_display:
        kwargs["x_display"] = cfg.thor_x_display
    return kwargs


class ThorBackend:
    """An AI2-THOR 5 controller that speaks :class:`colman.sim.protocol.Backend`.

    ``reset(scene)`` and ``step(action=..., agentId=i, **args)`` behave as the protocol says; actions of the
    protocol table that the build lacks are emulated (see ``thor_emulate``); any other action name goes to
    AI2-THOR unchanged. Invalid actions or arguments come back as failed events, as the protocol asks; a Unity
    process that crashes or stops answering raises :class:`BackendError`, and so does every call after it.
    """

    def __init__(
        self,
        cfg: SimConfig,
        *,
        scene: str = START_SCENE,
        build: ThorBuild | None = None,
        preflight: bool = True,
        init_params: Mapping[str, Any] | None = None,
    ) -> None:
        """``build`` overrides where the build is looked for; ``preflight=False`` skips the platform checks
        (Vulkan loader, X display) for a build known to start without them; ``init_params`` are extra Unity
        Initialize parameters (they win over colman's)."""
        if cfg.backend != "ai2thor":
            raise BackendError(f"ThorBackend needs --backend ai2thor, got {cfg.backend}")
        self.cfg = cfg
        self.build = build or resolve_build(cfg)
        if preflight:
            check_requirements(cfg, self.build)
        elif not self.build.executable.is_file():
            raise BackendError(f"no AI2-THOR build at {self.build.executable}")
        self.rng = random.Random()
        self._hidden: dict[str, str] = {}  # objectId -> objectType, objects colman took out of the scene
        self._removed: set[str] = set()  # those removed for good (RemoveFromScene) rather than disabled
        self._dead: str | None = None  # why the backend stopped working, once it has
        kwargs = {**controller_kwargs(cfg, scene), **(init_params or {})}
        if kwargs.get("snapToGrid") and not snap_to_grid(kwargs.get("rotateStepDegrees", 90.0)):
            raise BackendError(
                f"AI2-THOR refuses snapToGrid=True with rotateStepDegrees={kwargs['rotateStepDegrees']:g} (only 90, "
                "180 or 270); leave snapToGrid out, colman sends it only where the turn step allows it"
            )
        self._controller = start_controller(self.build, timeout=cfg.thor_start_timeout, **kwargs)
        self._proc = getattr(self._controller.server, "unity_proc", None)
        try:
            self.capabilities: frozenset[str] = thor_emulate.probe_actions(self)
            # the probes are real actions (a build's RandomlyCreateAndPlaceObjectOnFloor may move the agents):
            # reload the scene so that nothing they did reaches the first episode
            self.reset(scene)
        except BaseException:
            self.stop()
            raise

    # ------------------------------------------------------------------ protocol

    @property
    def last_event(self) -> ThorMultiAgentEvent:
        return self._last

    def reset(self, scene: str, **kwargs: Any) -> ThorMultiAgentEvent:
        """Load a scene (``FloorPlan201`` or ``FloorPlan201_physics``); objects colman hid come back.

        ``kwargs`` are Initialize parameters to change (ai2thor's ``reset``). A scene the build lacks and an
        Initialize that Unity refuses are told apart from a Unity process that died.
        """
        controller = self._working()
        self._hidden.clear()
        self._removed.clear()
        try:
            have = controller.scenes_in_build  # asked once per controller, then cached by ai2thor
        except Exception as e:  # noqa: BLE001 - any failure here is the connection's
            raise self._died("GetScenesInBuild", e) from e
        if have and controller.normalize_scene(scene) not in have:
            names = sorted(have)
            raise BackendError(
                f"this AI2-THOR build has no scene {scene} (it has {len(names)}: {names[0]} ... {names[-1]}); "
                "pass a scene name it has"
            )
        before = controller.last_event
        try:
            raw = controller.reset(scene, **kwargs)
        except Exception as e:  # noqa: BLE001 - sorted out below: a refusal, or the connection failed
            refused = None if self._process_gone() else refusal(controller, before)
            if refused is None:
                raise self._died(f"Reset {scene}", e) from e
            self._mark_dead(f"AI2-THOR refused {refused}")
            raise BackendError(
                f"AI2-THOR refused the settings when loading {scene} ({refused}); fix the [sim] options or the "
                "Initialize parameters and start a new backend"
            ) from e
        self._last = self._convert(raw)
        self._fix_horizons()
        return self._last

    def step(self, action: str | Mapping[str, Any] | None = None, **kwargs: Any) -> ThorMultiAgentEvent:
        if isinstance(action, Mapping):
            kwargs = {**{k: v for k, v in action.items() if k != "action"}, **kwargs}
            action = action.get("action")
        if not isinstance(action, str):
            raise BackendError(f"step() needs an action name, got {action!r}")
        self._working()
        agent_id = int(kwargs.get("agentId", 0))
        if action in thor_emulate.EMULATED:
            raw, ok, error, ret = thor_emulate.EMULATED[action](self, **kwargs)
            event = with_result(self._convert(raw, active=agent_id), action, ok, error, ret)
        else:
            if action == "TeleportObject":
                kwargs = self._teleport_object_args(kwargs)
            if action == "Pass" and "Pass" not in self.capabilities:
                action, kwargs = "Done", {"agentId": agent_id}  # a no-op every AI2-THOR build has
                event = with_result(self._convert(self.raw_step(action, **kwargs)), "Pass", True)
            else:
                event = self._convert(self.raw_step(action, **kwargs))
        self._last = event
        return event

    def stop(self) -> None:
        controller, self._controller = getattr(self, "_controller", None), None
        if controller is not None:
            try:
                controller.stop()
            except Exception:  # noqa: BLE001 - stopping a dead Unity process must not raise
                cleanup(controller)

    @property
    def unity_process(self) -> Any:
        """The Unity process (``subprocess.Popen``) behind this backend, for diagnostics; None before it started."""
        return getattr(self, "_proc", None)

    def __enter__(self) -> ThorBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ used by thor_emulate

    @property
    def raw_last_event(self) -> Any:
        return self._working().last_event

    def raw_step(self, action: str, **kwargs: Any) -> Any:
        """One AI2-THOR action as it is; invalid actions or arguments give ai2thor's failed event, not an error."""
        controller = self._working()
        before = controller.last_event
        try:
            return controller.step(action=action, **kwargs)
        except ValueError as e:
            # ai2thor raises ValueError for InvalidAction / MissingArguments / AmbiguousAction / InvalidArgument
            # after storing Unity's answer: the protocol reports those failures in the event instead. Only an answer
            # to this very action counts: a ValueError without one ("write to closed file" once ai2thor has stopped
            # its server) means the connection is gone, and the previous event must not pass for this step's.
            event = controller.last_event
            if event is not before and _action_failure(event):
                return event
            raise self._died(action, e) from e
        except Exception as e:  # noqa: BLE001 - UnityExited, TimeoutError, RuntimeError, BrokenPipeError ...
            raise self._died(action, e) from e

    def hide(self, object_ids: list[str], object_type: str, *, removed: bool = False) -> None:
        for object_id in object_ids:
            self._hidden[object_id] = object_type
            if removed:
                self._removed.add(object_id)

    def unhide(self, object_ids: list[str | None]) -> None:
        for object_id in object_ids:
            if object_id is not None:
                self._hidden.pop(object_id, None)

    def hidden_of_type(self, object_type: str) -> list[str]:
        return [i for i, t in self._hidden.items() if t == object_type and i not in self._removed]

    def is_disabled(self, object_id: str) -> bool:
        return object_id in self._hidden

    # ------------------------------------------------------------------ internals

    def _convert(self, raw: Any, active: int | None = None) -> ThorMultiAgentEvent:
        event = convert_event(raw, self.cfg.size, set(self._hidden))
        if active is not None and 0 <= active < len(event.events):
            event.active, event.metadata = active, event.events[active].metadata
        return event

    def _teleport_object_args(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        """The protocol's ``TeleportObject(objectId, position)`` in AI2-THOR 5's terms.

        AI2-THOR wants a rotation: the object keeps its own. It also refuses a move that collides unless
        ``forceAction``: the protocol's TeleportObject is a plain move (FurnLift lifts the TV through whatever is
        above it, as the embedded simulator does), so colman forces it unless the caller says otherwise. And it
        lets physics settle a non-kinematic object before answering (``checkIfObjectHasStoppedMoving`` when
        ``forceKinematic`` is false), so a lifted scene TV could be reported back where it fell: colman sends
        ``forceKinematic=True`` unless the caller says otherwise, so the object stays where it was put, as the
        TVs colman places on the floor already do.
        """
        out = dict(kwargs)
        out.setdefault("forceAction", True)
        out.setdefault("forceKinematic", True)
        if "rotation" not in out:
            obj = next(
                (o for o in self.raw_last_event.metadata.get("objects") or [] if o["objectId"] == out.get("objectId")),
                None,
            )
            if obj is not None:
                out["rotation"] = dict(obj["rotation"])
        return out

    def _fix_horizons(self) -> None:
        """Tilt every agent's camera to ``--horizon`` (Initialize has no such parameter)."""
        for i, e in enumerate(self._last.events):
            agent = e.metadata.get("agent") or {}
            if abs(float(agent.get("cameraHorizon", self.cfg.horizon)) - self.cfg.horizon) > 1e-3:
                self.raw_step(
                    "TeleportFull",
                    position=dict(agent["position"]),
                    rotation=dict(agent["rotation"]),
                    horizon=self.cfg.horizon,
                    standing=True,
                    forceAction=True,
                    agentId=i,
                )
        self._last = self._convert(self.raw_last_event)

    def _working(self) -> Any:
        """The controller, or BackendError when the backend was stopped or has died."""
        if self._dead is not None:
            raise BackendError(f"the AI2-THOR backend stopped working earlier ({self._dead}); create a new one")
        if self._controller is None:
            raise BackendError("the AI2-THOR backend was stopped; create a new one")
        return self._controller

    def _process_gone(self) -> bool:
        return self._proc is not None and self._proc.poll() is not None

    def _mark_dead(self, why: str) -> None:
        """Remember why, and kill Unity and remove its FIFOs (ai2thor may already have stopped its server)."""
        self._dead = why
        controller, self._controller = self._controller, None
        cleanup(controller)

    def _died(self, action: str, error: BaseException) -> BackendError:
        """The one-line error for a failed connection during ``action``; the backend is dead from then on."""
        if in_chain(error, TimeoutError) is not None:
            waited = getattr(getattr(self._controller, "server", None), "timeout", None) or STEP_TIMEOUT_S
            what = f"Unity process did not answer {action} within {waited:g} s (it hung, and was stopped)"
        else:
            gone, code = unity_exit(error, self._proc)
            if gone:
                what = f"Unity process {describe_exit(code)} during {action}"
            else:
                what = (
                    f"connection failed during {action} ({type(error).__name__}: {' '.join(str(error).split())[:120]})"
                )
        self._mark_dead(f"AI2-THOR's {what}")
        return BackendError(f"AI2-THOR's {what}; {logs_hint()}; start a new backend")


def _action_failure(event: Any) -> bool:
    """Whether an event is Unity's answer refusing an action (invalid action or arguments), not a failure of Unity."""
    meta = getattr(event, "metadata", None) or {}
    return not meta.get("lastActionSuccess", True) and meta.get("errorCode") in ACTION_FAILURE_CODES


#: ``make_backend`` overrides (AI2-THOR Initialize names, as ``colman.sim.embedded_settings`` uses) -> SimConfig fields.
_OVERRIDE_FIELDS = {
    "agentCount": "agents",
    "gridSize": "grid_size",
    "fieldOfView": "fov",
    "visibilityDistance": "visibility_distance",
    "rotateStepDegrees": "rotate_step",
    "horizon": "horizon",
    "makeAgentsVisible": "visible_agents",
}


def apply_overrides(cfg: SimConfig, overrides: Mapping[str, Any]) -> tuple[SimConfig, dict[str, Any]]:
    """Split ``make_backend`` overrides (AI2-THOR names) into a new config and extra Unity Initialize parameters.

    ``width``/``height`` set the frame size the agents get (Unity renders at least that large), the Initialize
    names of ``_OVERRIDE_FIELDS`` replace the config's values, ``cacheMB`` (the embedded renderer's cache) means
    nothing here, and any other name goes to Unity's Initialize as it is (``snapToGrid``, ``renderDepthImage`` ...).
    """
    changes: dict[str, Any] = {}
    extra = dict(overrides)
    extra.pop("cacheMB", None)
    width, height = extra.pop("width", None), extra.pop("height", None)
    if width is not None or height is not None:
        if width is not None and height is not None and width != height:
            raise BackendError(f"the AI2-THOR backend gives square frames; got width={width}, height={height}")
        changes["size"] = int(width if width is not None else height)
    for name, field in _OVERRIDE_FIELDS.items():
        if name in extra and hasattr(cfg, field):
            value = extra.pop(name)
            changes[field] = int(value) if field == "rotate_step" else value
    return (dataclasses.replace(cfg, **changes) if changes else cfg), extra


def make_backend(cfg: SimConfig, **overrides: Any) -> ThorBackend:
    """What ``colman.sim.make_backend`` calls for ``backend="ai2thor"`` (overrides: see :func:`apply_overrides`)."""
    cfg, extra = apply_overrides(cfg, overrides)
    return ThorBackend(cfg, init_params=extra)


def make_thor_backend(cfg: SimConfig) -> ThorBackend:
    """Same as ``ThorBackend(cfg)``."""
    return ThorBackend(cfg)
