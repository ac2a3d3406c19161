"""Adam whose state lives in shared memory, for hogwild A3C (Cordial Sync's ``SharedAdam``).

Every worker process holds the same optimiser object (inherited through ``torch.multiprocessing``), and the
moment estimates and step counts are shared tensors, so a step taken by any worker updates the one state. As in
Cordial Sync's ``rl_base/shared_optim.py``, steps are not locked against each other (hogwild): two workers may interleave their updates.
Defaults follow Cordial Sync's (its ``SharedAdam`` and ``utils/flag_parser.py``): betas (0.9, 0.999), eps 1e-3, amsgrad.

Speed: the step uses torch's fused Adam kernel (one pass over each tensor instead of ~8; it updates the shared
tensors in place like the per-tensor path), and the gradient's inf-norm clip (:mod:`colman.rl.maths.gradients`)
reads the gradients once. With FurnLift's short episodes a rollout can be a few joint steps, so these per-update
costs matter; bench/train.py measures the trainers that pay them.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from colman.rl.adapters import copy_weights
from colman.rl.strategies.batched.appliers import Applier


class SharedAdam(torch.optim.Adam):
    """``torch.optim.Adam`` with eagerly created state tensors moved to shared memory."""

    def __init__(
        self,
        params: Iterable[nn.Parameter],
        lr: float = 1e-4,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-3,
        weight_decay: float = 0.0,
        amsgrad: bool = True,
    ) -> None:
        # fused (or, where the kernel is missing, the per-tensor path): both update each state tensor in place,
        # which is what sharing needs
        params = list(params)
        fused = _fused_ok(params)
        super().__init__(
            params,
            lr=lr,
            betas=betas,
            eps=eps,
            weight_decay=weight_decay,
            amsgrad=amsgrad,
            foreach=False,
            fused=fused or None,
        )
        self._fused = fused
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.zeros((), dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                if amsgrad:
                    state["max_exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        self.share_memory()

    def share_memory(self) -> SharedAdam:
        """Move every state tensor to shared memory (again after ``load_state_dict``, which makes new tensors)."""
        for state in self.state.values():
            for v in state.values():
                if torch.is_tensor(v):
                    v.share_memory_()
        return self

    def load_state_dict(self, state_dict: dict) -> None:  # type: ignore[override]
        super().load_state_dict(state_dict)
        for group in self.param_groups:  # a checkpoint of an older colman stored foreach/fused flags: keep ours
            group["foreach"], group["fused"] = False, self._fused or None
        self.share_memory()

    def steps_taken(self) -> int:
        """Optimiser steps so far (the step count of the first parameter)."""
        for state in self.state.values():
            return int(state["step"].item())
        return 0


def _fused_ok(params: list[nn.Parameter]) -> bool:
    """Whether torch's fused Adam kernel takes these parameters (floating point, on CPU or CUDA)."""
    return all(p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in params)


def trainable_parameters(model: nn.Module) -> list[nn.Parameter]:
    """Parameters the optimiser updates: a frozen encoder (CLIP) has requires_grad False and stays out."""
    return [p for p in model.parameters() if p.requires_grad]


def push_gradients(local: nn.Module, shared: nn.Module) -> None:
    """Point the shared model's gradients at the local model's (the classic ``ensure_shared_grads``).

    In a worker process ``shared``'s ``.grad`` attributes are that process's own, so this is safe; the local
    gradients are fresh tensors after each ``backward`` into zeroed grads, hence the assignment every time.
    """
    for lp, sp in zip(local.parameters(), shared.parameters(), strict=True):
        if not sp.requires_grad:
            continue
        sp.grad = None if lp.grad is None else lp.grad


class SharedPush(Applier):
    """The hogwild worker's applier (Cordial Sync's A3C): its local copy ``local`` of the shared model pulls the
    shared weights before each rollout (the frozen parts once, here), and after the backward and the clip of the
    local gradient the gradient is pushed into ``shared`` and the shared Adam steps."""

    def __init__(self, local: nn.Module, shared: nn.Module) -> None:
        self.local, self.shared = local, shared
        copy_weights(local, shared, trainable_only=False)

    def pull(self) -> None:
        copy_weights(self.local, self.shared)

    def step(self, optimizer: torch.optim.Optimizer) -> None:
        push_gradients(self.local, self.shared)
        optimizer.step()
