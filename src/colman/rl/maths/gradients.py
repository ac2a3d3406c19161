"""The gradient clip every update strategy applies before its optimiser step (``--grad-clip``).

Cordial Sync's code clips the gradients' infinity norm (``clip_grad_norm_(..., norm_type=inf)``); this reads
the gradients once and scales them only when the norm is over the limit (``torch.nn.utils.clip_grad_norm_``
always rescales: a second pass over every gradient). It works on the gradients in place: the
one function of this folder that writes, and only into the tensors it is given.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


def clip_grad_inf_norm_(params: Iterable[nn.Parameter], max_norm: float) -> float:
    """Clip the gradients' infinity norm to ``max_norm`` in place; returns the norm before clipping.

    The same result as ``torch.nn.utils.clip_grad_norm_(params, max_norm, norm_type=inf)`` (scale
    ``max_norm / (norm + 1e-6)`` when that is below 1), reading the gradients once and writing them only when
    they are clipped.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return 0.0
    norm = torch.stack([g.detach().abs().max() for g in grads]).max()
    coef = max_norm / (float(norm) + 1e-6)
    if coef < 1.0:
        for g in grads:
            g.detach().mul_(coef)
    return float(norm)
