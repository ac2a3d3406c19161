"""The embedded simulator: 30 procedural living rooms, a numpy renderer and an AI2-THOR-shaped controller.

Three stages, each a folder: ``rooms/`` (the rooms as data), ``rendering/`` (drawing a view) and ``controller/``
(the controller, its world state, actions and events), over ``geometry`` and ``rng``, which the rooms and the
controller share. ``EmbeddedController`` is the entry point; ``load_scene`` gives the rooms as data. See
docs/simulator.md and docs/architecture.md.
"""

from colman.sim.embedded.controller.controller import EmbeddedController
from colman.sim.embedded.rooms.catalogue import SCENE_NAMES, load_scene
from colman.sim.embedded.rooms.scene import Scene, SceneObject

__all__ = ["SCENE_NAMES", "EmbeddedController", "Scene", "SceneObject", "load_scene"]
