"""Weight initialisation in the order Cordial Sync's FurnLift models do it (facts read in its ``models.py``).

The reference constructors first set the actor to ``norm_col_init(0.01)``, then ``self.apply(weights_init)``
re-draws every Linear and Conv2d, and only then are the talk / reply symbol classifiers (and the central model's
marginal actors) set to ``norm_col_init(0.01)``. The net effect, which colman reproduces:

- every Conv2d / Linear (actors and critics included): uniform(+-sqrt(6 / (fan_in + fan_out))) with
  fan_in = in * k * k and fan_out = out * k * k, bias 0; conv weights then scaled by the ReLU gain;
- LSTM weights and biases: PyTorch's default uniform(+-1/sqrt(hidden)) (``weights_init`` matches only "Conv"
  and "Linear" class names); embeddings: PyTorch's default N(0, 1);
- talk / reply symbol classifiers and the central model's marginal actors: "normalised columns" (each output
  unit's weight row drawn from N(0, 1) and rescaled to L2 norm 0.01), bias 0.

Modules with a ``reset_head_parameters`` method apply that last step to their own layers. Frozen encoders (CLIP)
are never touched: they are not registered submodules.
"""

from __future__ import annotations

import math

import torch
from torch import nn

NORM_COL_STD = 0.01  # Cordial Sync's norm_col_init(..., 0.01) for the symbol classifiers and central marginals


def fan_uniform_(weight: torch.Tensor) -> None:
    """Cordial Sync's ``weights_init`` bound for a Linear ([out, in]) or Conv2d ([out, in, k, k]) weight."""
    receptive = weight[0, 0].numel() if weight.dim() > 2 else 1
    fan_in = weight.shape[1] * receptive
    fan_out = weight.shape[0] * receptive
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    with torch.no_grad():
        weight.uniform_(-bound, bound)


def norm_col_(weight: torch.Tensor, std: float) -> None:
    """Each output unit's weight vector ~ N(0, 1), rescaled to L2 norm ``std`` (Cordial Sync's norm_col_init)."""
    with torch.no_grad():
        weight.normal_(0.0, 1.0)
        weight.mul_(std / weight.pow(2).sum(1, keepdim=True).sqrt())


def init_policy_(model: nn.Module) -> None:
    """Initialise a freshly built policy in place (then modules re-initialise their norm-column layers)."""
    relu_gain = nn.init.calculate_gain("relu")
    for mod in model.modules():
        if isinstance(mod, nn.Conv2d | nn.Linear):
            fan_uniform_(mod.weight)
            if isinstance(mod, nn.Conv2d):
                with torch.no_grad():
                    mod.weight.mul_(relu_gain)
            if mod.bias is not None:
                nn.init.zeros_(mod.bias)
    for mod in model.modules():
        reset = getattr(mod, "reset_head_parameters", None)
        if callable(reset):
            reset()


def init_norm_col_(layer: nn.Linear, std: float = NORM_COL_STD) -> None:
    """A layer the reference re-initialises after ``weights_init``: norm-column weights, zero bias."""
    norm_col_(layer.weight, std)
    nn.init.zeros_(layer.bias)
