"""Supervised CLIP fine-tuning settings (``colman finetune-clip``)."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option
from colman.errors import ConfigError


@dataclass(frozen=True)
class FinetuneConfig(ConfigBase):
    section = "finetune"

    dataset: str | None = option(None, "Dataset folder written by colman collect (required).", cli="data")
    model: str = option(
        "ViT-B-32",
        "open_clip model name (open_clip.list_models()), or a JSON model config file to register under its file name.",
    )
    pretrained: str = option(
        "none",
        "Start weights: none (random init), openai (downloads through open_clip; needs internet), or a local weights "
        "file / colman checkpoint.",
    )
    freeze: str = option(
        "all-but-last",
        "What to freeze: all-but-last (everything but the final projection layers and the logit scale, the paper's "
        "'all but the last fully-connected layers'), none, or N (the stem and the first N transformer blocks of both "
        "towers; the public code froze 6).",
    )
    cache: bool = option(
        True,
        "With a frozen trunk, compute the frozen part once per image and prompt and train the rest from that cache "
        "(--no-cache: the plain loop, every step through the whole model).",
    )
    cache_dtype: str = option(
        "float32", "Precision of the cached trunk outputs (float16 halves the memory).", choices=("float32", "float16")
    )
    epochs: int = option(20, "Passes over the training split.", min=1, max=100_000)
    batch_size: int = option(32, "Frames per optimisation step.", min=1, max=65_536)
    optimizer: str = option(
        "adamw", "adamw, or sgd with --momentum (the public code used SGD).", choices=("adamw", "sgd")
    )
    momentum: float = option(0.2, "SGD momentum (0.2 as in the COLMAN code; AdamW ignores it).", min=0.0, max=1.0)
    lr: float = option(1e-4, "Peak learning rate.", min=0.0, max=10.0)
    weight_decay: float = option(0.0, "Decoupled weight decay (AdamW) or L2 (SGD).", min=0.0, max=10.0)
    schedule: str = option(
        "cosine", "Learning-rate schedule over all steps after a 5% linear warm-up.", choices=("cosine", "constant")
    )
    split_by: str | None = option(
        None, "Override the dataset's split: scene or image (default: the split the dataset was collected with)."
    )
    eval_every: int = option(1, "Score the val split every this many epochs.", min=1)
    device: str = option("auto", "cpu, cuda, or auto (cuda when available).", choices=("auto", "cpu", "cuda"))
    threads: int = option(
        0, "torch CPU threads (0: every CPU this process may use, whatever OMP_NUM_THREADS says).", min=0, max=1024
    )
    verify: bool = option(
        True, "Check every shard's sha256 before training and refuse a corrupted dataset (--no-verify: sizes only)."
    )

    def validate(self) -> None:
        if self.freeze not in ("all-but-last", "none") and not (self.freeze.isdigit()):
            raise ConfigError(
                f"finetune.freeze = {self.freeze!r} is not all-but-last, none or a number of blocks; pass --freeze "
                "with one of those"
            )
        if self.split_by not in (None, "scene", "image"):
            raise ConfigError(
                f"finetune.split_by = {self.split_by!r} is not scene or image; pass --split-by scene|image"
            )
