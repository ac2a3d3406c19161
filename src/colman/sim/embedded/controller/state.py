"""What the object actions and the visibility query use of the controller that runs them.

:mod:`~colman.sim.embedded.controller.actions` and :mod:`~colman.sim.embedded.controller.visibility` read and
change the state of the :class:`~colman.sim.embedded.controller.controller.EmbeddedController` that dispatches
to them; they name it by this protocol, so that neither imports the controller that imports them.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from colman.sim.embedded.controller.table import ObjectTable
from colman.sim.embedded.controller.world import Pose
from colman.sim.embedded.rendering.camera import Camera
from colman.sim.embedded.rendering.render import Renderer
from colman.sim.embedded.rng import StableRandom
from colman.sim.embedded.rooms.scene import Scene, SceneObject


class ControllerState(Protocol):
    """A controller's loaded room, its objects and agents, its camera and renderer (set by ``reset``)."""

    scene: Scene | None
    registry: list[SceneObject]  # every object the room has had since the reset: buffer id OBJ_BASE + index
    table: ObjectTable  # the objects present now
    poses: list[Pose]  # one per agent
    rng: StableRandom  # the episode's stream (reset's seed)
    settings: dict[str, Any]  # the AI2-THOR settings (controller.SETTINGS names)
    grid: float
    camera: Camera
    renderer: Renderer

    def set_table(self, table: ObjectTable) -> None:
        """Make ``table`` the objects present (after an action removed, created or moved one)."""

    def reachable_cells(self) -> list[tuple[int, int]]:
        """Grid cells (i, j) of the largest connected free area, sorted."""

    def free_area(self, obstacles: np.ndarray) -> tuple[set[tuple[int, int]], list[tuple[int, int]]]:
        """The largest connected free area (and its cells sorted) with these obstacle footprints."""
