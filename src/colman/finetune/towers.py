"""Cutting an open_clip model into a frozen trunk and a trainable head, for both towers.

With everything before some point frozen, the frozen part gives the same output for an image every epoch (the
frames are fixed and CLIP has no dropout or batch statistics), so it is computed once and cached; training then
runs only the head on the cached outputs. ``head(trunk(x))`` is exactly ``encode_image(x)`` /
``encode_text(x)`` (tested), so the cached loop optimises the same function as the plain open_clip loop.

Cut points (``--freeze``):

- ``all-but-last``: the paper's "freeze all but the last fully-connected layers": only the final projections
  (``visual.proj``, ``text_projection``) and the logit scale train; the trunk output is the pooled,
  normalised-by-LN feature before the projection (one vector per image / prompt).
- ``N``: the stem (patch/token embedding, positions, pre-LN) and the first N transformer blocks of both towers
  are frozen (the public COLMAN code froze blocks 0-5, i.e. N=6); the trunk output is the token sequence after
  block N. N larger than a tower's depth freezes all its blocks (its final LN and projection still train).
- ``none``: nothing is frozen; there is no trunk.

Supported for open_clip's ViT image tower with a standard text transformer (built-in or ``CustomTextCLIP``);
other towers (ResNet, timm, HF text) can be fine-tuned with ``--freeze none``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from colman.encoders.clip import class_logits
from colman.errors import ConfigError

PROJECTION = "all-but-last"


def _blocks(
    transformer: nn.Module, x: torch.Tensor, start: int, stop: int | None, attn_mask: Any = None
) -> torch.Tensor:
    """Run resblocks[start:stop] of an open_clip Transformer (batch-first tensors in and out)."""
    batch_first = getattr(transformer, "batch_first", True)
    if not batch_first:
        x = x.transpose(0, 1)
    for blk in list(transformer.resblocks)[start:stop]:
        x = blk(x, attn_mask=attn_mask)
    if not batch_first:
        x = x.transpose(0, 1)
    return x


@dataclass
class _Text:
    """The text tower's parts, wherever open_clip keeps them (on CLIP itself, or in CustomTextCLIP.text)."""

    owner: nn.Module
    custom: bool

    def shorten(self, tokens: torch.Tensor) -> torch.Tensor:
        """Drop the padding after the last end-of-text token when that changes nothing.

        With a causal mask and the feature taken at the end-of-text token, no position after it can influence the
        output, so running 77 positions for prompts of ~8 tokens is wasted work (about 8x on the text tower).
        Other text towers (bidirectional, padding masks, first/last pooling) keep the full context.
        """
        o = self.owner
        pool = o.pool_type if self.custom else o.text_pool_type
        if o.attn_mask is None or pool != "argmax" or getattr(o, "use_pad_mask", False):
            return tokens
        return tokens[:, : int(tokens.argmax(dim=-1).max()) + 1]

    def embeds(self, tokens: torch.Tensor) -> tuple[torch.Tensor, Any]:
        o = self.owner
        n = tokens.shape[1]
        if self.custom:
            x, mask = o._embeds(tokens)
        else:
            cast = o.transformer.get_cast_dtype()
            x = o.token_embedding(tokens).to(cast) + o.positional_embedding[:n].to(cast)
            mask = o.attn_mask
        if mask is not None and mask.ndim == 2:
            mask = mask[:n, :n]
        return x, mask

    @property
    def transformer(self) -> nn.Module:
        return self.owner.transformer

    def pool(self, x: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        from open_clip.transformer import text_global_pool  # start-up time: open_clip (and torch) load only for CLIP

        o = self.owner
        x = o.ln_final(x)
        if self.custom:
            return text_global_pool(x, tokens, pool_type=o.pool_type, eos_token_id=getattr(o, "eos_id", None))
        return text_global_pool(x, tokens, o.text_pool_type, eos_token_id=getattr(o, "text_eos_id", None))

    def project(self, pooled: torch.Tensor) -> torch.Tensor:
        proj = self.owner.text_projection
        if proj is None:
            return pooled
        return proj(pooled) if isinstance(proj, nn.Linear) else pooled @ proj

    def stem_params(self) -> list[nn.Parameter]:
        o = self.owner
        return [*o.token_embedding.parameters(), o.positional_embedding]


class TowerSplit:
    """Trunk/head functions and the freezing of one open_clip model for one ``--freeze`` setting."""

    def __init__(self, model: nn.Module, freeze: str) -> None:
        self.model = model
        self.freeze = freeze
        self.cut: int | None = None if freeze in (PROJECTION, "none") else int(freeze)
        # start-up time: open_clip (and torch) load only for CLIP
        from open_clip.transformer import TextTransformer, VisionTransformer

        text = getattr(model, "text", None)
        self.text: _Text | None = None
        if isinstance(text, TextTransformer) and text.cls_emb is None:
            self.text = _Text(text, custom=True)
        elif hasattr(model, "token_embedding") and hasattr(model, "transformer"):
            self.text = _Text(model, custom=False)
        if freeze == "none":
            return
        visual = getattr(model, "visual", None)
        if not isinstance(visual, VisionTransformer) or visual.attn_pool is not None:
            raise ConfigError(
                f"--freeze {freeze} needs an open_clip ViT image tower; this model has "
                f"{type(visual).__name__}: pass --freeze none"
            )
        if self.text is None:
            raise ConfigError(f"--freeze {freeze} needs a standard open_clip text transformer; pass --freeze none")
        self.visual = visual

    @property
    def cached(self) -> bool:
        return self.freeze != "none"

    # ---- freezing -------------------------------------------------------------------------------------------------
    def apply_freeze(self) -> list[nn.Parameter]:
        """Set requires_grad per the cut; returns the trainable parameters."""
        m = self.model
        for p in m.parameters():
            p.requires_grad_(self.freeze == "none")
        if self.freeze == "none":
            return list(m.parameters())
        frozen: set[int] = set()
        if self.freeze == PROJECTION:
            trainable = [self.visual.proj]
            proj = self.text.owner.text_projection
            trainable += list(proj.parameters()) if isinstance(proj, nn.Module) else [proj]
        else:
            v = self.visual
            stem = [*v.conv1.parameters(), v.class_embedding, v.positional_embedding, *v.ln_pre.parameters()]
            stem += [p for blk in list(v.transformer.resblocks)[: self.cut] for p in blk.parameters()]
            stem += self.text.stem_params()
            stem += [p for blk in list(self.text.transformer.resblocks)[: self.cut] for p in blk.parameters()]
            frozen = {id(p) for p in stem}
            trainable = [p for p in m.parameters() if id(p) not in frozen]
        trainable += [p for p in (getattr(m, "logit_scale", None), getattr(m, "logit_bias", None)) if p is not None]
        seen: set[int] = set()
        out = []
        for p in trainable:
            if p is not None and id(p) not in seen:
                seen.add(id(p))
                p.requires_grad_(True)
                out.append(p)
        return out

    # ---- image tower ----------------------------------------------------------------------------------------------
    def image_trunk(self, images: torch.Tensor) -> torch.Tensor:
        v = self.visual
        x = v._embeds(images)
        if self.cut is None:  # projection only: the pooled feature
            x = _blocks(v.transformer, x, 0, None)
            pooled, _ = v._pool(x)
            return pooled
        return _blocks(v.transformer, x, 0, self.cut)

    def image_head(self, cache: torch.Tensor) -> torch.Tensor:
        v = self.visual
        if self.cut is None:
            pooled = cache
        else:
            x = _blocks(v.transformer, cache, self.cut, None)
            pooled, _ = v._pool(x)
        return pooled @ v.proj if v.proj is not None else pooled

    # ---- text tower -----------------------------------------------------------------------------------------------
    def text_full(self, tokens: torch.Tensor) -> torch.Tensor:
        """The whole text tower (``encode_text``) on the shortened prompts; used when nothing is frozen."""
        if self.text is None:
            return self.model.encode_text(tokens)
        tokens = self.text.shorten(tokens)
        x, mask = self.text.embeds(tokens)
        x = _blocks(self.text.transformer, x, 0, None, mask)
        return self.text.project(self.text.pool(x, tokens))

    def text_trunk(self, tokens: torch.Tensor) -> torch.Tensor:
        tokens = self.text.shorten(tokens)
        x, mask = self.text.embeds(tokens)
        if self.cut is None:
            x = _blocks(self.text.transformer, x, 0, None, mask)
            return self.text.pool(x, tokens)
        return _blocks(self.text.transformer, x, 0, self.cut, mask)

    def text_head(self, cache: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        if self.cut is None:
            return self.text.project(cache)
        tokens = self.text.shorten(tokens)
        with torch.no_grad():  # only the attention mask is needed (the stem is frozen)
            _, mask = self.text.embeds(tokens)
        x = _blocks(self.text.transformer, cache, self.cut, None, mask)
        return self.text.project(self.text.pool(x, tokens))


def logits(model: nn.Module, image_features: torch.Tensor, text_features: torch.Tensor) -> torch.Tensor:
    """CLIP's class logits with the model's learnt scale and bias: the function RL's text feature uses too
    (colman.encoders.clip.class_logits), so a fine-tuned checkpoint gives RL the softmax it was trained on."""
    return class_logits(image_features, text_features, model.logit_scale, getattr(model, "logit_bias", None))
