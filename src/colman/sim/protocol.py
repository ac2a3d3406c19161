"""The backend protocol: the small subset of ``ai2thor.controller.Controller`` that colman uses.

Task code (``colman.tasks``) talks only to this protocol, so it runs unchanged on the embedded simulator
(``colman.sim.embedded``) and on AI2-THOR (``colman.sim.thor``). The shapes follow AI2-THOR 5.0.0:

- ``controller.reset(scene)`` loads a scene and returns a :class:`MultiAgentEvent`;
- ``controller.step(action="MoveAhead", agentId=1, **args)`` runs one action of one agent and returns a
  :class:`MultiAgentEvent` whose ``events[i]`` is agent i's :class:`Event` (``.metadata``, ``.frame`` ...);
  ``.metadata`` of the multi-agent event is that of the agent that acted.
- failures do not raise: ``metadata["lastActionSuccess"]`` is False and ``metadata["errorMessage"]`` says why.

Metadata fields used by colman (AI2-THOR names):
``metadata["agent"]`` = ``{"position": {x, y, z}, "rotation": {x, y, z}, "cameraHorizon": float}``;
``metadata["objects"]`` = list of ``{"objectId", "objectType", "position", "rotation", "visible", "distance",
"axisAlignedBoundingBox": {"center", "size", "cornerPoints"}}``;
``metadata["lastAction"]``, ``["lastActionSuccess"]``, ``["errorMessage"]``, ``["actionReturn"]``,
``["agentId"]``, ``["sceneName"]``.

Actions colman needs from every backend (arguments as AI2-THOR names them):

===============================  ==========================================================================
``GetReachablePositions``        ``actionReturn`` = list of ``{"x","y","z"}`` on the grid
``TeleportFull``                 ``position={x,y,z}, rotation={"y": deg}, horizon, standing=True, agentId``
``MoveAhead/MoveBack/MoveLeft/MoveRight``   one grid step; fail into walls, furniture and other agents
``RotateLeft/RotateRight``       by ``rotateStepDegrees`` (or ``degrees=``)
``Pass``                         do nothing (succeeds)
``DisableAllObjectsOfType``      ``objectType``: remove every object of that type from the scene
``CreateObjectOnFloor``          ``objectType``, optional ``position={x,z}``/``rotation``; random free spot
                                 otherwise; ``actionReturn`` = the new objectId (colman name; AI2-THOR's
                                 2020 build called it RandomlyCreateAndPlaceObjectOnFloor)
``GetPositionsObjectVisibleFrom``  ``objectId``: ``actionReturn`` = list of poses
                                 ``{"x","y","z","rotation","horizon"}`` (agent standing there, turned so,
                                 sees the object)
``TeleportObject``               ``objectId, position={x,y,z}``: move an object (used to lift the TV)
===============================  ==========================================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

#: Actions every backend must accept (see the table above).
REQUIRED_ACTIONS = (
    "GetReachablePositions",
    "TeleportFull",
    "MoveAhead",
    "MoveBack",
    "MoveLeft",
    "MoveRight",
    "RotateLeft",
    "RotateRight",
    "Pass",
    "DisableAllObjectsOfType",
    "CreateObjectOnFloor",
    "GetPositionsObjectVisibleFrom",
    "TeleportObject",
)


@runtime_checkable
class Event(Protocol):
    """What one agent sees and knows after a step.

    Optional, not part of the protocol (AI2-THOR's events lack it): ``object_visible(object_id) -> bool``, what
    ``metadata["objects"]`` says of that object's ``visible`` without making the objects list. The embedded
    simulator's events have it (``colman.sim.embedded.controller.events``); a task asks for it with ``getattr`` and
    reads the list where it is missing (``colman.tasks.furnlift``).
    """

    metadata: dict[str, Any]

    @property
    def frame(self) -> np.ndarray:  # (H, W, 3) uint8 RGB
        ...

    @property
    def depth_frame(self) -> np.ndarray | None:  # (H, W) float32 metres
        ...

    @property
    def instance_masks(self) -> Mapping[str, np.ndarray]:  # objectId -> (H, W) bool
        ...

    @property
    def instance_detections2D(self) -> Mapping[str, tuple[int, int, int, int]]:  # objectId -> (x1, y1, x2, y2)
        ...


@runtime_checkable
class MultiAgentEvent(Protocol):
    events: Sequence[Event]
    metadata: dict[str, Any]


@runtime_checkable
class Backend(Protocol):
    """A simulator controller colman can drive."""

    @property
    def last_event(self) -> MultiAgentEvent: ...

    def reset(self, scene: str, **kwargs: Any) -> MultiAgentEvent: ...

    def step(self, action: str | Mapping[str, Any] | None = None, **kwargs: Any) -> MultiAgentEvent: ...

    def stop(self) -> None: ...
