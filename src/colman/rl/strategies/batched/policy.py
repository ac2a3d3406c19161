"""The policy side of the batched learner: where the model runs, and the loss terms of N environments at once.

- :func:`resolve_device`: ``--device auto|cpu|cuda`` -> a ``torch.device`` (auto without CUDA: the CPU, with a note);
- :func:`amp_note`: what ``--amp`` does on the device (a CPU without bfloat16 instructions runs it in software);
- :func:`prepare_model`: the model on that device with channels-last convolution weights (the convolutions then
  run in the NHWC layout the frames arrive in: faster on CPU and CUDA, the same numbers up to rounding);
- :class:`BatchedPolicy`: a model of the ``PolicyOutput`` contract (colman's policies, the toy model) stepped for
  N environments in one forward, with the per-env recurrent state, sampling, and the per-step A3C / imitation
  quantities of a rollout ``[T, N, K]`` from its T outputs concatenated along the batch (one set of small ops).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from colman.errors import ConfigError
from colman.policies.distributions import (
    PolicyOutput,
    entropy,
    joint_entropy,
    joint_log_probs,
    log_prob,
    sample,
)

State = tuple[Tensor, ...]


def resolve_device(want: str, note: Callable[[str], None] | None = None) -> torch.device:
    """``auto`` -> cuda when torch sees a CUDA device, else the CPU (said through ``note``); ``cuda`` needs one."""
    cuda = torch.cuda.is_available()
    if want == "auto":
        if not cuda and note is not None:
            note("--device auto: torch sees no CUDA device, training on the CPU")
        return torch.device("cuda" if cuda else "cpu")
    if want == "cuda" and not cuda:
        raise ConfigError(
            "--device cuda: torch sees no CUDA device (no GPU, or a CPU-only torch build); use --device cpu or auto"
        )
    if want not in ("cpu", "cuda"):
        raise ConfigError(f"unknown device {want!r}; use auto, cpu or cuda")
    return torch.device(want)


def cpu_has_bf16() -> bool:
    """Whether this CPU runs bfloat16 convolutions and matrix products in hardware (AMX or AVX512-BF16, as oneDNN
    sees it: e.g. Intel Xeon from Cooper Lake and Sapphire Rapids on, AMD from Zen 4 on); elsewhere bfloat16 runs in software."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def amp_note(device: torch.device, amp: bool, bf16: Callable[[], bool] = cpu_has_bf16) -> str | None:
    """What ``--amp`` means on ``device``: None without it; on a CPU, whether bfloat16 runs in hardware."""
    if not amp:
        return None
    if device.type != "cpu":
        return "--amp: the policy forward under bfloat16 autocast (the losses in float32)"
    if bf16():
        return "--amp: the policy forward under bfloat16 autocast on this CPU's bfloat16 instructions (the losses in float32)"
    return ("--amp: this CPU has no bfloat16 instructions (AMX or AVX512-BF16): the bfloat16 forward runs in "
            "software, slower than float32; leave --amp off here")  # fmt: skip


def prepare_model(model: nn.Module, device: torch.device) -> nn.Module:
    """Move the model to ``device`` and give its 4-D (convolution) weights the channels-last layout."""
    return model.to(device=device, memory_format=torch.channels_last)


def make_optimizer(model: nn.Module, lr: float) -> torch.optim.Adam:
    """Adam with the hogwild trainer's settings (betas 0.9/0.999, eps 1e-3, amsgrad; fused kernel) on the model's
    device; one process owns it, so nothing is shared."""
    params = [p for p in model.parameters() if p.requires_grad]
    fused = all(p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in params)
    return torch.optim.Adam(
        params, lr=lr, betas=(0.9, 0.999), eps=1e-3, amsgrad=True, foreach=False, fused=fused or None
    )


class FrameBuffer:
    """The N environments' frames ``[N, A, H, W, 3]`` uint8 (the environment bank's ``frames``), copied to the
    device once per joint step.

    On CUDA the copy is asynchronous from pinned host memory: the bank's own frames where they are pinned (the
    environments in this process), else a pinned staging copy (shared memory of the sampler processes); the
    sampling that follows waits for it before any environment writes the frames again. On the CPU the model gets
    a copy of the frames.
    """

    def __init__(self, bank: Any, device: torch.device) -> None:
        self.bank, self.device = bank, device
        self._staging: Tensor | None = None

    @property
    def view(self) -> np.ndarray | None:
        return self.bank.frames

    def tensor(self) -> Tensor:
        view = self.bank.frames
        assert view is not None, "no frames yet"
        host = torch.from_numpy(view)
        if self.device.type != "cuda":
            return host.clone()
        if not self.bank.pinned:
            if self._staging is None:
                self._staging = torch.empty(host.shape, dtype=torch.uint8).pin_memory()
            host = self._staging.copy_(host)
        return host.to(self.device, non_blocking=True)


class BatchedPolicy:
    """A ``PolicyOutput`` model over N environments: forward, state, sampling and a rollout's loss terms."""

    def __init__(self, model: nn.Module, device: torch.device, *, amp: bool = False) -> None:
        self.model, self.device, self.amp = model, device, amp
        self.central = getattr(model, "kind", "") == "central"

    def autocast(self) -> AbstractContextManager[object]:
        if not self.amp:
            return nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)

    def initial_state(self, n: int) -> State:
        return tuple(s.to(self.device) for s in self.model.initial_state(n))

    @staticmethod
    def reset_state(state: State, done: Tensor) -> State:
        """Zero the rows of the environments whose episode ended (``done [N]`` bool)."""
        keep = (~done).to(device=state[0].device, dtype=state[0].dtype)
        return tuple(s * keep.view(-1, *([1] * (s.dim() - 1))) for s in state)

    @staticmethod
    def detach_state(state: State) -> State:
        return tuple(s.detach() for s in state)

    def forward(
        self, frames: Tensor, state: State, goals: list[str | None] | None = None
    ) -> tuple[PolicyOutput, State]:
        """frames ``[N, A, H, W, 3]`` uint8 on the device, each env's target class -> (output in float32, new state)."""
        goal = list(goals) if goals is not None and getattr(self.model, "goal_conditioned", False) else None
        with self.autocast():
            out = self.model(frames, state) if goal is None else self.model(frames, state, goal=goal)
        if self.amp:  # the losses and the sampling in float32
            for name in ("values", "log_alpha", "log_pi", "log_joint"):
                v = getattr(out, name)
                if v is not None:
                    setattr(out, name, v.float())
        return out, out.state

    @staticmethod
    def sample(out: PolicyOutput, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """Joint actions ``[N, A]`` and SYNC components ``[N]`` (CPU longs), one draw per environment."""
        with torch.no_grad():
            s = sample(out, generator)
        return s.actions.cpu(), s.component.cpu()

    def values(self, out: PolicyOutput) -> Tensor:
        """[N, K]: the critic per agent (central: K = 1)."""
        return out.values[:, :1] if self.central else out.values

    def agent_rewards(self, rewards: np.ndarray) -> Tensor:
        """[N, A] rewards -> [N, K] (a central critic learns their sum)."""
        r = torch.as_tensor(rewards, dtype=torch.float32)
        return r.sum(1, keepdim=True) if self.central else r

    def terms(
        self, outs: Sequence[PolicyOutput], actions: Tensor, components: Tensor, joint: bool
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """log-probabilities, entropies, values ``[T, N, K]`` and (``joint``) joint log-probs ``[T, N, n, n]``.

        ``actions [T, N, A]``, ``components [T, N]``: what was taken (expert steps hold the expert's actions, as in
        Cordial Sync's worker). The T outputs are concatenated along the batch (t-major), so this is one set of ops.
        """
        t, n = actions.shape[:2]

        def cat(name: str) -> Tensor | None:
            first = getattr(outs[0], name)
            return None if first is None else torch.cat([getattr(o, name) for o in outs])

        out = PolicyOutput(
            outs[0].kind, torch.cat([o.values for o in outs]), (), log_alpha=cat("log_alpha"), log_pi=cat("log_pi"),
            log_joint=cat("log_joint"), shared_critic=outs[0].shared_critic,
        )  # fmt: skip
        dev = out.values.device
        comp = None if out.log_alpha is None else components.reshape(-1).to(dev)
        lp = log_prob(out, actions.reshape(t * n, -1).to(dev), comp)
        if self.central:
            lp, ent, val = lp[:, :1], joint_entropy(out)[:, None], out.values[:, :1]
        else:
            ent, val = entropy(out), out.values
        jl = None
        if joint:
            full = joint_log_probs(out)
            jl = full.view(t, n, *full.shape[1:])
        k = lp.shape[-1]
        return lp.view(t, n, k), ent.view(t, n, k), val.reshape(t, n, -1)[..., :k], jl
