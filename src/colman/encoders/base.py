"""What every visual encoder offers, and the one frame layout the models accept.

Frames reach the models as uint8 RGB straight from the environment: ``[B, A, H, W, 3]`` (B environments, A agents,
the layout ai2thor's ``event.frame`` and the embedded simulator produce). ``[B, A, 3, H, W]`` is accepted too. Each
encoder does its own normalisation, so the environment never needs to know which encoder is in use.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from colman.errors import ConfigError


class Encoder(nn.Module):
    """A visual encoder: uint8 frames ``[N, 3, H, W]`` -> features ``[N, output_dim]``.

    ``input_size`` is the square frame side the encoder wants (the environment renders at that size; other sizes are
    resized). ``frozen`` encoders are not trained, their parameters are not part of the policy's ``parameters()`` or
    checkpoint, and their outputs may be cached.
    """

    output_dim: int
    input_size: int
    frozen: bool = False

    def describe(self) -> dict[str, Any]:
        """What a checkpoint records about this encoder (strings and numbers only)."""
        return {"output_dim": self.output_dim, "input_size": self.input_size, "frozen": self.frozen}


def as_frames(frames: Any, n_agents: int) -> torch.Tensor:
    """Accept ``[B, A, H, W, 3]`` or ``[B, A, 3, H, W]`` uint8 (tensor or numpy) -> ``[B, A, 3, H, W]`` uint8."""
    x = torch.as_tensor(frames)
    if x.dtype != torch.uint8:
        raise ConfigError(f"frames must be uint8 RGB (0-255), got dtype {x.dtype}; pass the environment's raw frames")
    if x.dim() != 5 or x.shape[1] != n_agents:
        raise ConfigError(
            f"frames must have shape [B, {n_agents}, H, W, 3] (or [B, {n_agents}, 3, H, W]), got {list(x.shape)}"
        )
    if x.shape[-1] == 3 and x.shape[2] != 3:
        return x.permute(0, 1, 4, 2, 3).contiguous()  # one memory layout: same numbers whichever layout came in
    if x.shape[2] == 3:
        return x.contiguous()
    raise ConfigError(f"frames must be RGB with 3 channels first or last, got shape {list(x.shape)}")


def resize_square(x: torch.Tensor, size: int, mode: str = "bilinear") -> torch.Tensor:
    """Resize float images ``[N, 3, H, W]`` to ``size`` x ``size`` (both sides scaled, as ScaleBothSides does)."""
    if x.shape[-2:] == (size, size):
        return x
    return nn.functional.interpolate(x, size=(size, size), mode=mode, antialias=True, align_corners=False)
