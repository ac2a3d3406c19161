"""The CUDA path on FurnLift, where torch sees a GPU (scripts/gpu_check.sh runs these with ``pytest -m cuda``).

- the model on the GPU computes what it computes on the CPU (float32 with TF32 off: the same numbers up to
  rounding; ``--amp``: bfloat16 close to them), for the CNN and a CLIP;
- a batched run on CUDA with ``--amp`` and sampler processes moves to the CPU on resume and back (``--device`` may
  change on resume), and ``colman eval`` reads its checkpoint on the CPU.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from colman.cli.app import main
from colman.config import ModelConfig
from colman.policies.registry import build_model
from colman.rl.checkpoint import load_checkpoint
from colman.rl.strategies.batched.policy import BatchedPolicy, prepare_model

pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device here: the FurnLift CUDA path is "
                       "tested where torch sees one"),
]  # fmt: skip


@pytest.fixture
def no_tf32():
    """float32 convolutions and matrix products in full float32 (CUDA's default may use TF32 for them)."""
    saved = torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32
    torch.backends.cudnn.allow_tf32 = torch.backends.cuda.matmul.allow_tf32 = False
    yield
    torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32 = saved


@pytest.mark.parametrize("encoder", ["cnn", "clip"])
def test_the_gpu_forward_is_the_cpu_forward(encoder: str, tiny_clip: str, no_tf32: None) -> None:
    cfg = ModelConfig(encoder="clip", text=True, clip_model=tiny_clip) if encoder == "clip" else ModelConfig()
    torch.manual_seed(0)
    cpu_model = build_model(cfg)
    gpu_model = build_model(cfg)
    gpu_model.load_state_dict(cpu_model.state_dict())
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    side = getattr(cpu_model, "input_size", None) or 84
    frames = torch.randint(0, 256, (4, 2, side, side, 3), dtype=torch.uint8)
    outs = {}
    for name, model, dev, amp in (("cpu", cpu_model, cpu, False), ("cuda", gpu_model, cuda, False),
                                  ("amp", gpu_model, cuda, True)):  # fmt: skip
        policy = BatchedPolicy(prepare_model(model, dev), dev, amp=amp)
        with torch.no_grad():
            out, _ = policy.forward(frames.to(dev), policy.initial_state(4))
        outs[name] = out
    ref, gpu, amp = outs["cpu"], outs["cuda"], outs["amp"]
    assert gpu.values.device.type == "cuda" and amp.log_pi.dtype == torch.float32
    assert torch.allclose(gpu.log_pi.cpu(), ref.log_pi, atol=1e-4) and torch.allclose(gpu.values.cpu(), ref.values,
                                                                                        atol=1e-4)  # fmt: skip
    # bfloat16 keeps 8 bits of mantissa: the action probabilities agree to a few hundredths
    assert (amp.log_pi.exp().cpu() - ref.log_pi.exp()).abs().max() < 0.05


def test_a_cuda_run_resumes_on_the_cpu_and_back_and_evaluates(tmp_path: Path) -> None:
    runs = str(tmp_path / "runs")
    common = ["--runs-dir", runs, "--scenes", "FloorPlan201,FloorPlan202", "--scene-type", "static",
              "--max-agent-steps", "24", "--trainer", "batched", "--envs", "4", "--rollout", "6", "--val-every", "4",
              "--val-episodes", "1", "--checkpoint-every", "4", "--no-emissions", "--no-progress"]  # fmt: skip
    assert main(["train", "--name", "g", "--episodes", "8", "--device", "cuda", "--amp", "--samplers", "2",
                 *common]) == 0  # fmt: skip
    first = load_checkpoint(tmp_path / "runs" / "g")
    assert first["counters"]["episodes"] == 8 and first["counters"]["updates"] > 0
    assert main(["train", "--resume", "g", "--episodes", "12", "--device", "cpu", *common]) == 0
    assert load_checkpoint(tmp_path / "runs" / "g")["counters"]["episodes"] == 12
    assert main(["train", "--resume", "g", "--episodes", "16", "--device", "cuda", *common]) == 0
    last = load_checkpoint(tmp_path / "runs" / "g")
    assert last["counters"]["episodes"] == 16 and last["counters"]["updates"] > first["counters"]["updates"]
    weights = last["policy"]["state_dict"].values()
    assert all(torch.isfinite(w).all() for w in weights if w.is_floating_point())
    code = main(["eval", "--checkpoint", str(tmp_path / "runs" / "g" / "checkpoints" / "last.pt"), "--split", "val",
                 "--scenes", "FloorPlan221", "--episodes", "1", "--runs-dir", runs, "--name", "ev", "--no-emissions"])  # fmt: skip
    assert code == 0
