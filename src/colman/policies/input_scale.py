"""How strongly each input block of a policy can move its first trained layer, and whether it can learn from it.

A frozen encoder's features enter the policy unnormalised (as in the reference code); the policy's first trained
layer (the TBONE LSTM's input weights, or the central model's fusing Linear) starts at PyTorch's or Cordial Sync's
initialisation whatever that scale is. Two measures of whether the scale leaves the policy something to learn from:

- :func:`input_scales`: per input block (the visual features, the goal vector), the across-frame standard deviation
  of that block's share of the first layer's pre-activations, averaged over the layer's units. A block whose share
  barely moves from frame to frame is close to a constant input, whatever it encodes.
- :func:`probe`: the policy's own input path (the agent embedding, an ``LSTMCell`` at its default initialisation,
  and a linear read-out) trained with the trainer's Adam (lr 1e-3, eps 1e-3, amsgrad) to predict a label from the
  features, for a fixed number of steps; the held-out log-loss against the constant guess's.

docs/models.md reports both for each ``--text-feature``; ``bench/text_feature.py`` measures them.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from colman.policies.model import PolicyModel
from colman.policies.tbone import AGENT_EMBED, HIDDEN


def _first_layer(model: PolicyModel) -> torch.Tensor:
    """The first trained layer's weights, ``[units, inputs]``; inputs start with one agent's features."""
    core = getattr(model, "core", None)
    if core is not None:
        return core.lstm.weight_ih.detach()
    return model.fuse.weight.detach()  # type: ignore[union-attr]  # central: both agents' features side by side


@torch.no_grad()
def input_scales(model: PolicyModel, frames: Any, goal: Any = None) -> dict[str, float]:
    """{block: mean over units of the across-frame std of the block's pre-activation share}, for the ``visual``
    block (the encoder's output) and, for a goal-conditioned model, the ``goal`` block. ``frames``: uint8
    ``[B, A, H, W, 3]``; every agent's frame counts as one frame (the agents share the first layer)."""
    was = model.training
    model.eval()
    try:
        feats = model.encode(frames, goal)  # [B, A, D]
    finally:
        model.train(was)
    x = feats.reshape(-1, feats.shape[-1]).float()
    w = _first_layer(model).float()
    visual = int(model.encoder.output_dim)
    blocks = {"visual": slice(0, visual)}
    if model.goal is not None:
        blocks["goal"] = slice(visual, visual + int(model.goal.output_dim))
    out = {}
    for name, cols in blocks.items():
        share = x[:, cols] @ w[:, cols].T  # [frames, units]
        out[name] = float(share.std(0, correction=0).mean())
    return out


def probe(
    features: torch.Tensor,
    labels: torch.Tensor,
    *,
    steps: int = 175,
    batch: int = 32,
    held_out: float = 0.25,
    seed: int = 0,
) -> dict[str, float]:
    """Train the policy's input path on ``features [N, D]`` -> ``labels [N]`` (0/1) and score it on held-out rows.

    Returns the held-out log-loss of the probe (``loss``), of the constant guess at the training rows' rate
    (``constant``), and their ratio's gain ``1 - loss / constant`` (``gain``: 0 = learnt nothing). The rows are
    split at random (``seed``) before training; the same seed gives the same split and the same initial weights.
    """
    if features.dim() != 2 or labels.shape != features.shape[:1]:
        raise ValueError(f"features must be [N, D] and labels [N]; got {tuple(features.shape)}, {tuple(labels.shape)}")
    g = torch.Generator().manual_seed(seed)
    n = features.shape[0]
    order = torch.randperm(n, generator=g)
    n_test = max(1, int(round(n * held_out)))
    test, train = order[:n_test], order[n_test:]
    x, y = features.float(), labels.float()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        embed = nn.Parameter(torch.rand(1, AGENT_EMBED))  # as the policy: torch.rand, learnt
        lstm = nn.LSTMCell(x.shape[1] + AGENT_EMBED, HIDDEN)
        head = nn.Linear(HIDDEN, 1)
    params = [embed, *lstm.parameters(), *head.parameters()]
    opt = torch.optim.Adam(params, lr=1e-3, eps=1e-3, amsgrad=True)  # the trainer's optimiser settings

    def logits(rows: torch.Tensor) -> torch.Tensor:
        inp = torch.cat([x[rows], embed.expand(len(rows), -1)], dim=1)
        h, _ = lstm(inp)
        return head(h).squeeze(-1)

    for _ in range(steps):
        rows = train[torch.randint(len(train), (min(batch, len(train)),), generator=g)]
        loss = nn.functional.binary_cross_entropy_with_logits(logits(rows), y[rows])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        got = float(nn.functional.binary_cross_entropy_with_logits(logits(test), y[test]))
    rate = float(y[train].mean().clamp(1e-6, 1 - 1e-6))
    yt = y[test]
    constant = float(-(yt * math.log(rate) + (1 - yt) * math.log(1 - rate)).mean())
    return {"loss": got, "constant": constant, "gain": 1.0 - got / constant if constant > 0 else 0.0}
