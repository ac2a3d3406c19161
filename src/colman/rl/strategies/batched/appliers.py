"""How a rollout's gradient becomes an optimiser step: the learner's one rollout, three appliers.

:class:`~colman.rl.strategies.batched.learner.BatchedLearner` runs the rollout and its backward; its applier decides
what the gradient does, between the backward and the inf-norm clip (``reduce``) and after it (``step``), and which
weights the next rollout plays with (``pull``):

- :class:`Applier` (``--trainer batched``): the learner's Adam steps the learner's model;
- :class:`~colman.rl.strategies.hogwild.shared_optim.SharedPush` (hogwild, the paper's A3C): the worker's local copy
  pulls the shared weights before each rollout and pushes its gradient into the shared model, whose shared Adam
  steps;
- :class:`~colman.rl.strategies.distributed.sync.GradientAllReduce` (``--distributed``): the ranks' gradients are
  summed before every rank steps its Adam the same way.
"""

from __future__ import annotations

import torch
from torch import nn


class Applier:
    """The learner's own optimiser steps the learner's model (``--trainer batched``)."""

    #: every process takes part in each update, with a gradient or not (an all-reduce)
    collective = False

    def pull(self) -> None:
        """Before a rollout: the weights it plays with are the learner's own."""

    def reduce(self, params: list[nn.Parameter], has_gradient: bool) -> bool:
        """Between the backward and the clip; says whether there is a gradient to step on."""
        return has_gradient

    def step(self, optimizer: torch.optim.Optimizer) -> None:
        """After the clip: one optimiser step."""
        optimizer.step()
