"""Policy model settings: encoder, communication, head."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from colman.config.core import ConfigBase, option
from colman.errors import ConfigError

#: The class-prompt features a CLIP + text policy reads (colman.encoders.clip.text_feature computes them).
TEXT_FEATURES = ("similarity", "logits", "softmax", "standardised")
#: What a model config recorded before ``text_feature`` existed fed with ``text = true``.
TEXT_FEATURE_BEFORE = "softmax"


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
        "CLIP: 50 class-prompt features instead of the image embedding (the paper's WT).",
    )
    text_feature: str = option(
        "similarity",
        "With --text: similarity (raw dot products, the COLMAN code), logits, softmax (the paper) or standardised.",
        choices=TEXT_FEATURES,
    )
    head: str = option(
        "sync",
        "Joint-policy head: independent marginals, SYNC mixture of marginals, or one central 25-way policy.",
        choices=("marginal", "sync", "central"),
    )
    mixture: int = option(2, "SYNC: number of mixture components m.", min=1, max=64)
    comm: bool = option(
        True,
        "TBONE talk/reply between the agents (--no-comm: each hears itself); the central head has none.",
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
        "The target class as policy input: none (the paper's), text (its prompt through CLIP's text tower) or "
        "learned (a vector per class).",
        choices=("none", "text", "learned"),
    )
    cnn_channels: int = option(
        0,
        "CNN: final conv channels (0 = automatic: 64 for SYNC, 19 for central, for marginal the SYNC model's "
        "parameter count).",
        min=0,
        max=1024,
    )
    cache_size: int = option(
        65536, "Frozen-encoder cache: most frame embeddings kept in memory (0 disables).", min=0, max=10_000_000
    )

    @classmethod
    def upgrade_recorded(cls, data: Mapping[str, Any]) -> dict[str, Any]:
        """A CLIP + text run recorded before ``text_feature`` existed fed the softmax."""
        out = dict(data)
        if "text_feature" not in out and out.get("text"):
            out["text_feature"] = TEXT_FEATURE_BEFORE
        return out

    def validate(self) -> None:
        if self.text and self.encoder != "clip":
            raise ConfigError("model.text needs the CLIP encoder; pass --encoder clip with --text, or drop --text")
        if self.text_feature != "similarity" and not self.text:
            raise ConfigError(
                f"model.text_feature = {self.text_feature!r} shapes the text feature; pass --text with it, or drop "
                "--text-feature"
            )
        if self.text_feature == "standardised" and not self.clip_checkpoint:
            raise ConfigError(
                "--text-feature standardised needs the train-split statistics that colman finetune-clip stores; "
                "pass --clip-checkpoint clip_best.pt, or another --text-feature"
            )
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
