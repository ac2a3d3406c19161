"""Simulator backends behind one protocol (:mod:`colman.sim.protocol`): the embedded rooms and AI2-THOR."""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

from colman.config.sim import SimConfig
from colman.errors import ConfigError, NotBuiltError
from colman.sim.protocol import REQUIRED_ACTIONS, Backend

__all__ = ["REQUIRED_ACTIONS", "Backend", "embedded_settings", "make_backend"]


def embedded_settings(cfg: SimConfig) -> dict[str, Any]:
    """The controller settings (AI2-THOR names) a SimConfig stands for."""
    return {
        "agentCount": cfg.agents,
        "gridSize": cfg.grid_size,
        "width": cfg.size,
        "height": cfg.size,
        "fieldOfView": cfg.fov,
        "visibilityDistance": cfg.visibility_distance,
        "rotateStepDegrees": float(cfg.rotate_step),
        "horizon": cfg.horizon,
        "cacheMB": cfg.cache_mb,
        "makeAgentsVisible": cfg.visible_agents,
    }


def make_backend(cfg: SimConfig | None = None, **overrides: Any) -> Backend:
    """A controller for ``cfg.backend``; ``overrides`` are controller settings in AI2-THOR names (width=224, ...).

    The AI2-THOR backend lives in ``colman.sim.thor`` (its ``make_backend(cfg, **overrides)``), imported only
    when asked for, so ai2thor is never imported for the embedded backend.
    """
    cfg = cfg or SimConfig()
    if cfg.backend == "embedded":
        # start-up time: the AI2-THOR backend never builds the embedded rooms
        from colman.sim.embedded import EmbeddedController

        return EmbeddedController(**{**embedded_settings(cfg), **overrides})
    try:
        thor = importlib.import_module("colman.sim.thor")
    except ModuleNotFoundError as exc:
        if exc.name != "colman.sim.thor":
            raise
        raise NotBuiltError("the AI2-THOR backend is not built yet; use --backend embedded") from None
    if overrides:  # the AI2-THOR backend is configured by its SimConfig: fold the overrides back into it
        changes: dict[str, Any] = {}
        for key, value in overrides.items():
            if key not in _CONFIG_FIELDS:
                raise ConfigError(f"make_backend: {key!r} cannot be set for the ai2thor backend; use one of "
                                  f"{', '.join(sorted(_CONFIG_FIELDS))}")  # fmt: skip
            changes[_CONFIG_FIELDS[key]] = int(value) if key == "rotateStepDegrees" else value
        cfg = dataclasses.replace(cfg, **changes)
    make = getattr(thor, "make_thor_backend", None) or thor.make_backend
    return make(cfg)


#: Controller settings (AI2-THOR names) and the SimConfig field each stands for.
_CONFIG_FIELDS = {
    "agentCount": "agents",
    "gridSize": "grid_size",
    "width": "size",
    "height": "size",
    "fieldOfView": "fov",
    "visibilityDistance": "visibility_distance",
    "rotateStepDegrees": "rotate_step",
    "horizon": "horizon",
    "makeAgentsVisible": "visible_agents",
}
