"""One reader of colman CLIP checkpoints: RL's encoder (``--clip-checkpoint``) and ``colman finetune-clip
--pretrained FILE`` (continuing from one) load a checkpoint through :mod:`colman.encoders.clip_load`, so they accept
the same files and build the same network; checkpoints written by the fine-tuning code before the readers were
merged still load in both."""

from __future__ import annotations

import torch

from colman.classes import CLASSES, prompts
from colman.encoders.clip_load import load_clip
from colman.finetune.models import build_model

TINY_CLIP = "colman-tiny-test"  # registered by the tiny_clip fixture (tests/conftest.py)


def _old_finetune_checkpoint(path, state_dict) -> None:
    """The payload ``colman finetune-clip`` wrote before the change (commit e59ab25, ``_checkpoint_meta`` plus the
    final entries), key for key, written with torch.save as atomic_torch_save does."""
    import open_clip

    template = "a photo of a {}"
    meta = {
        "format": "colman-finetune-clip",
        "version": 1,
        "open_clip_model": TINY_CLIP,
        "open_clip_config": open_clip.get_model_config(TINY_CLIP),
        "preprocess": {"size": 64, "mean": [0.48145466, 0.4578275, 0.40821073],
                       "std": [0.26862954, 0.26130258, 0.27577711], "interpolation": "bicubic", "resize_mode": "shortest"},
        "classes": list(CLASSES),
        "prompts": prompts(template),
        "prompt_template": template,
        "freeze": "none",
        "start_weights": "none",
        "colman_version": "0.2.0",
        "data": {"dir": "/data/frames", "manifest_sha256": "0" * 64, "split_by": "scene",
                 "frames": {"train": 8, "val": 2, "test": 2}},
    }  # fmt: skip
    torch.save({**meta, "state_dict": state_dict, "epoch": 3, "metrics": {"val": {"map": 0.5}, "test": {}}}, path)


def _tuned() -> dict[str, torch.Tensor]:
    import open_clip

    torch.manual_seed(4)
    model = open_clip.create_model(TINY_CLIP, pretrained=None)
    return {k: v.clone() for k, v in model.state_dict().items()}


def _same(model: torch.nn.Module, sd: dict[str, torch.Tensor]) -> bool:
    got = model.state_dict()
    return set(got) == set(sd) and all(torch.equal(got[k], sd[k]) for k in sd)


def test_a_checkpoint_the_old_finetune_code_wrote_loads_for_rl_and_for_finetuning(tmp_path, tiny_clip) -> None:
    sd = _tuned()
    path = tmp_path / "clip_best.pt"
    _old_finetune_checkpoint(path, sd)
    rl = load_clip("ViT-B-32", checkpoint=str(path))
    assert rl.source == "colman" and rl.model_name == TINY_CLIP and _same(rl.model, sd)
    assert rl.preprocess["size"] == 64 and rl.preprocess["interpolation"] == "bicubic"
    model, name, source = build_model("ViT-B-32", str(path), seed=0)  # --pretrained FILE: continue fine-tuning
    assert name == TINY_CLIP and source.startswith("colman checkpoint") and _same(model, sd)
    assert any(p.requires_grad for p in model.parameters())  # fine-tuning gets a trainable model, RL a frozen one
    assert not any(p.requires_grad for p in rl.model.parameters())


def test_finetuning_reads_what_rl_reads_a_data_parallel_state_dict(tmp_path, tiny_clip) -> None:
    # A checkpoint saved from a DataParallel / DDP model has "module." in front of every key: RL's loader always
    # stripped it, fine-tuning's own reader refused the file ("does not fit"); one reader takes it in both.
    sd = _tuned()
    path = tmp_path / "ddp.pt"
    torch.save({"open_clip_model": TINY_CLIP, "state_dict": {f"module.{k}": v for k, v in sd.items()}}, path)
    assert _same(load_clip("ViT-B-32", checkpoint=str(path)).model, sd)
    model, name, _ = build_model("ViT-B-32", str(path), seed=0)
    assert name == TINY_CLIP and _same(model, sd)
