"""Policy model settings: encoder, communication, head."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option
from colman.errors import ConfigError


@dataclass(frozen=True)
class ModelConfig(ConfigBase):
    section = "model"

    encoder: str = option(
        "cnn",
        "Visual encoder: the 4-layer CNN on 84x84, or a frozen CLIP image encoder at its model's input size "
        "(224x224 for ViT-B-32).",
        choices=("cnn", "clip"),
    )
    text: bool = option(
        False,
        "CLIP only: feed the 50-d softmax over class-prompt similarities instead of the image "
        "embedding (the paper's WT).",
    )
    head: str = option(
        "sync",
        "Joint-policy head: independent marginals, SYNC mixture of marginals, or one central 25-way policy.",
        choices=("marginal", "sync", "central"),
    )
    mixture: int = option(2, "SYNC: number of mixture components m.", min=1, max=64)
    comm: bool = option(
        True,
        "TBONE talk/reply communication between the agents (--no-comm: each hears itself); marginal and SYNC heads "
        "only: the central model sees both frames and has no messages.",
    )
    clip_model: str = option("ViT-B-32", "CLIP: open_clip model name.")
    clip_pretrained: str = option(
        "none", "CLIP: none (random init), an open_clip tag such as openai (downloads), or a local weights file."
    )
    clip_checkpoint: str | None = option(
        None, "CLIP: a checkpoint written by colman finetune-clip (overrides --clip-model/--clip-pretrained)."
    )
    goal_embedding: str = option(
        "none",
        "The target class as policy input: none (the paper's TV-only model), text (the prompt's embedding by "
        "CLIP's frozen text tower; with the CNN, the CLIP of --clip-checkpoint), or learned (one trained vector "
        "per class; cannot generalise to classes never trained on).",
        choices=("none", "text", "learned"),
    )
    cnn_channels: int = option(
        0,
        "CNN: final conv channels (0 = automatic: 64 for SYNC, 19 for central, and for "
        "marginal the width that matches the SYNC model's parameter count).",
        min=0,
        max=1024,
    )
    cache_size: int = option(
        65536, "Frozen-encoder cache: most frame embeddings kept in memory (0 disables).", min=0, max=10_000_000
    )

    def validate(self) -> None:
        if self.text and self.encoder != "clip":
            raise ConfigError("model.text needs the CLIP encoder; pass --encoder clip with --text, or drop --text")
        # CLIP weights asked for with the CNN encoder: refused, not ignored (the run would train a CNN silently)
        text_tower = self.goal_embedding == "text"  # the CNN's text goal reads CLIP's text tower
        if self.encoder == "cnn" and text_tower and not self.clip_checkpoint and self._pretrained_none():
            raise ConfigError(
                "model.goal_embedding = text with the CNN needs CLIP weights for its text tower; pass "
                "--clip-checkpoint (from colman finetune-clip) or --clip-pretrained, or --goal-embedding learned"
            )
        if self.clip_checkpoint and self.encoder != "clip" and not text_tower:
            raise ConfigError(
                "model.clip_checkpoint needs the CLIP encoder; pass --encoder clip with --clip-checkpoint, "
                "or drop --clip-checkpoint"
            )
        if not self._pretrained_none() and self.encoder != "clip" and not text_tower:
            raise ConfigError(
                "model.clip_pretrained needs the CLIP encoder; pass --encoder clip with --clip-pretrained, "
                "or drop --clip-pretrained"
            )
        if self.cnn_channels and self.encoder != "cnn":
            raise ConfigError("model.cnn_channels sets the CNN's width; drop --cnn-channels or pass --encoder cnn")

    def _pretrained_none(self) -> bool:
        return (self.clip_pretrained or "none").strip().lower() in ("", "none")
