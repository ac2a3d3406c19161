"""Fingerprints of model weights that hold on every CPU, for fixtures recorded on one machine.

A seeded model's initial weights come from the same random stream everywhere, but the kernels that turn it into
weights differ per CPU (a fused multiply-add here, not there), so the same seed gives weights equal only to about
one float32 ulp across CPUs, and a sha1 of their bytes holds on one CPU only. Three float64 moments per tensor
(sum, sum of squares, and a sum weighted by position, which sees a permutation or a transposition) compared within
a tolerance far above that rounding and far below any real change (another layer, init or order) do hold.
"""

from __future__ import annotations

import torch

#: a real change moves a moment by ~1e-2 or more; float32 rounding across CPUs by ~1e-6 for a million weights
ATOL, RTOL = 1e-4, 1e-6


def moments(state: dict[str, torch.Tensor]) -> dict[str, list[float]]:
    """{name: [sum, sum of squares, position-weighted sum]} of every floating tensor, in float64."""
    out = {}
    for name in sorted(state):
        t = state[name]
        if not t.is_floating_point():
            out[name] = [float(t.double().sum()), float(t.double().pow(2).sum()), float(t.numel())]
            continue
        x = t.detach().double().reshape(-1)
        w = torch.linspace(-1.0, 1.0, x.numel(), dtype=torch.float64) if x.numel() > 1 else torch.ones(1).double()
        out[name] = [float(x.sum()), float(x.pow(2).sum()), float((x * w).sum())]
    return out


def assert_same_weights(state: dict[str, torch.Tensor], want: dict[str, list[float]]) -> None:
    """The weights' names and moments are the recorded ones, within float32 rounding across CPUs."""
    got = moments(state)
    assert sorted(got) == sorted(want)
    for name, m in got.items():
        for a, b in zip(m, want[name], strict=True):
            assert abs(a - b) <= ATOL + RTOL * abs(b), f"{name}: moments {m} against recorded {want[name]}"
