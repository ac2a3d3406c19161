"""Simulator settings (both backends)."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option

#: The --help panel of the AI2-THOR backend's own options.
THOR = "AI2-THOR (--backend ai2thor)"


@dataclass(frozen=True)
class SimConfig(ConfigBase):
    section = "sim"

    backend: str = option(
        "embedded",
        "Simulator backend: the built-in embedded rooms, or AI2-THOR (needs a Unity build).",
        choices=("embedded", "ai2thor"),
    )
    size: int = option(84, "Width and height in pixels of the egocentric frames the agents see.", min=16, max=1024)
    agents: int = option(2, "Number of agents in the scene.", min=1, max=4)
    grid_size: float = option(0.25, "Grid step in metres for moves and reachable positions.", min=0.05, max=1.0)
    rotate_step: int = option(
        90, "Degrees turned by RotateLeft/RotateRight (30 for CLIP data collection).", choices=(15, 30, 45, 90)
    )
    horizon: float = option(
        0.0, "Camera pitch in degrees, down positive (COLMAN uses 0, Cordial Sync 30).", min=-30.0, max=60.0
    )
    fov: float = option(
        90.0, "Vertical field of view of the agents' cameras in degrees (AI2-THOR's fieldOfView).", min=30.0, max=150.0
    )
    visibility_distance: float = option(
        1.25,
        "An object counts as visible only within this many metres (Cordial Sync's and the COLMAN code use 1.25, the paper says 1.5).",
        min=0.1,
        max=20.0,
    )
    visible_agents: bool = option(
        True, "Agents see each other's bodies (Cordial Sync's visible_agents; False for its 'noimplicit' variants)."
    )
    cache_mb: int = option(
        256,
        "Embedded backend: MB of rendered views each environment adds to its process's shared view cache (0 = "
        "none); the 20 training rooms need about 1 GB at 84x84.",
        min=0,
        max=65536,
    )
    thor_build: str | None = option(
        None, "AI2-THOR: path to a prefetched Unity build executable or release folder.", panel=THOR
    )
    thor_commit: str | None = option(
        None, "AI2-THOR: build commit id to use from ~/.ai2thor (default: ai2thor's pinned one).", panel=THOR
    )
    thor_platform: str = option(
        "cloudrendering",
        "AI2-THOR: headless Vulkan CloudRendering, or an X display (Linux64).",
        choices=("cloudrendering", "x11"),
        panel=THOR,
    )
    thor_x_display: str | None = option(None, "AI2-THOR: X display such as :0 for the x11 platform.", panel=THOR)
    thor_start_timeout: float = option(
        60.0,
        "AI2-THOR: seconds to wait for the Unity process to connect before giving up.",
        min=1.0,
        max=3600.0,
        panel=THOR,
    )
    thor_render_size: int = option(
        300,
        "AI2-THOR: width and height Unity renders at; frames and masks are resized to --size for the agents.",
        min=64,
        max=2048,
        panel=THOR,
    )
    thor_quality: str = option(
        "Very Low",
        "AI2-THOR: Unity render quality (Cordial Sync used Very Low).",
        choices=("Very Low", "Low", "Medium", "MediumCloseFitShadows", "High", "Very High", "Ultra"),
        panel=THOR,
    )
