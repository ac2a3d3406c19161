"""The embedded simulator: 30 procedural living rooms, a numpy renderer and an AI2-THOR-shaped controller.

``EmbeddedController`` is the entry point; ``scenes.load_scene`` gives the rooms as data. See docs/simulator.md.
"""

from colman.sim.embedded.controller.controller import EmbeddedController
from colman.sim.embedded.rooms.scene import SCENE_NAMES, Scene, SceneObject, load_scene

__all__ = ["SCENE_NAMES", "EmbeddedController", "Scene", "SceneObject", "load_scene"]
