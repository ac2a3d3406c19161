"""The trainer's fast paths give the same numbers as the plain ones: the inf-norm clip, the fused shared Adam (and
a checkpoint of an older optimiser still loads into it)."""

from __future__ import annotations

import pytest
import torch

from colman.rl.maths.gradients import clip_grad_inf_norm_
from colman.rl.strategies.hogwild.shared_optim import SharedAdam

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


@pytest.mark.parametrize("scale", [0.1, 10.0])
def test_inf_norm_clip_matches_torch(scale):
    torch.manual_seed(0)
    a = [torch.nn.Parameter(torch.zeros(4, 3)), torch.nn.Parameter(torch.zeros(5))]
    b = [torch.nn.Parameter(torch.zeros(4, 3)), torch.nn.Parameter(torch.zeros(5))]
    for p, q in zip(a, b, strict=True):
        p.grad = torch.randn_like(p) * scale
        q.grad = p.grad.clone()
    norm = clip_grad_inf_norm_(a, 3.0)
    ref = torch.nn.utils.clip_grad_norm_(b, 3.0, norm_type=float("inf"))
    assert norm == pytest.approx(float(ref))
    for p, q in zip(a, b, strict=True):
        assert torch.allclose(p.grad, q.grad, atol=1e-7)
    assert max(float(p.grad.abs().max()) for p in a) <= 3.0 + 1e-5


def test_fused_shared_adam_follows_torch_adam_and_loads_old_state():
    torch.manual_seed(0)
    w1 = torch.nn.Parameter(torch.randn(6, 4))
    w2 = torch.nn.Parameter(w1.detach().clone())
    ours = SharedAdam([w1], lr=0.01)
    ref = torch.optim.Adam([w2], lr=0.01, eps=1e-3, amsgrad=True, foreach=False)
    assert ours.param_groups[0]["fused"]
    for k in range(5):
        g = torch.randn(6, 4) * (k + 1)
        w1.grad, w2.grad = g.clone(), g.clone()
        ours.step()
        ref.step()
    assert torch.allclose(w1, w2, atol=1e-6) and ours.steps_taken() == 5
    # the state of a per-tensor (non-fused) optimiser, as older checkpoints hold it, loads and stays fused + shared
    w3 = torch.nn.Parameter(w1.detach().clone())
    again = SharedAdam([w3], lr=0.01)
    again.load_state_dict(ref.state_dict())
    assert again.param_groups[0]["fused"] and not again.param_groups[0]["foreach"]
    assert again.state[w3]["exp_avg"].is_shared() and again.steps_taken() == 5
    w3.grad = torch.ones(6, 4)
    again.step()
    assert again.steps_taken() == 6
