"""Weight initialisation as the anchors' A3C models do it (facts read in Cordial Sync's models.py, not its code).

- every Conv2d / Linear: uniform(+-sqrt(6 / (fan_in + fan_out))) with fan_in = in * k * k and fan_out = out * k * k,
  bias 0; conv weights then scaled by the ReLU gain;
- LSTM biases 0;
- actor and critic layers: "normalised columns" (each output unit's weight row drawn from N(0, 1) and rescaled to
  norm ``std``: 0.01 for actors, so the first policies are near uniform; 1.0 for critics), bias 0.

Frozen encoders (CLIP) are never touched: they are not registered submodules.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def fan_uniform_(weight: torch.Tensor) -> None:
    """The anchors' ``weights_init`` bound for a Linear ([out, in]) or Conv2d ([out, in, k, k]) weight."""
    receptive = weight[0, 0].numel() if weight.dim() > 2 else 1
    fan_in = weight.shape[1] * receptive
    fan_out = weight.shape[0] * receptive
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    with torch.no_grad():
        weight.uniform_(-bound, bound)


def norm_col_(weight: torch.Tensor, std: float) -> None:
    """Each output unit's weight vector ~ N(0, 1), rescaled to L2 norm ``std``."""
    with torch.no_grad():
        weight.normal_(0.0, 1.0)
        weight.mul_(std / weight.pow(2).sum(1, keepdim=True).sqrt())


def init_policy_(model: nn.Module) -> None:
    """Initialise a freshly built policy in place (heads then re-initialise their actor/critic layers)."""
    relu_gain = nn.init.calculate_gain("relu")
    for mod in model.modules():
        if isinstance(mod, nn.Conv2d | nn.Linear):
            fan_uniform_(mod.weight)
            if isinstance(mod, nn.Conv2d):
                with torch.no_grad():
                    mod.weight.mul_(relu_gain)
            if mod.bias is not None:
                nn.init.zeros_(mod.bias)
        elif isinstance(mod, nn.LSTMCell | nn.LSTM):
            for name, prm in mod.named_parameters():
                if name.startswith("bias"):
                    nn.init.zeros_(prm)
    for mod in model.modules():
        reset = getattr(mod, "reset_head_parameters", None)
        if callable(reset):
            reset()


def init_actor_(layer: nn.Linear, std: float = 0.01) -> None:
    norm_col_(layer.weight, std)
    nn.init.zeros_(layer.bias)


def init_critic_(layer: nn.Linear) -> None:
    norm_col_(layer.weight, 1.0)
    nn.init.zeros_(layer.bias)
