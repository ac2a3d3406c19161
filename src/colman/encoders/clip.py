"""Frozen CLIP image encoder (open_clip), with or without the 50-class text feature.

Without text the policy sees CLIP's image embedding (512-d for ViT-B-32, unnormalised, as the COLMAN code feeds it).
With text it sees 50 numbers per frame, one per class prompt of colman.classes in class order, instead of the image
embedding; ``--text-feature`` picks which (:func:`text_feature`):

- ``similarity`` (default): the raw dot products of the image features with the prompts' text features, neither
  normalised, as the COLMAN code computes them (``image_features @ text_features.T``, the code that produced the
  paper's numbers; it tokenised the characters of its class string instead of 50 prompts, colman does not copy that).
- ``logits``: ``class_logits``, exp(logit_scale) * cosine + logit_bias with the model's own scale and bias.
- ``softmax``: the softmax of the logits over the 50 classes, the paper's "Softmax ... 1x50". 50 numbers that sum to
  one move the LSTM's gates hundreds of times less than any other input (docs/models.md measures it).
- ``standardised``: that softmax per class, minus its train-split mean, over its train-split std, the statistics
  ``colman finetune-clip`` computes with its best model and stores in its checkpoint (colman's, not the paper's).

``class_logits`` is the one function ``colman finetune-clip`` trains with, so a fine-tuned checkpoint gives RL the
very logits and softmax it was fine-tuned on.

Frames get CLIP's own preprocessing (resize with CLIP's interpolation, centre crop, CLIP mean/std) done on tensors,
not the ImageNet normalisation the COLMAN code applied. The open_clip model is held outside the module tree: it is
not in ``parameters()`` (an optimiser never sees it) nor in ``state_dict()`` (a policy checkpoint records how to
rebuild it instead), but ``.to(device)`` / ``share_memory()`` still move it. Text embeddings are computed once, here.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from colman.classes import CLASSES, prompt_name, prompts
from colman.encoders.base import Encoder
from colman.encoders.cache import EmbeddingCache
from colman.encoders.clip_load import LoadedClip, load_clip
from colman.errors import CheckpointError


def clip_preprocess(frames: torch.Tensor, cfg: dict[str, Any], device: torch.device | None = None) -> torch.Tensor:
    """uint8 ``[N, 3, H, W]`` -> float CLIP input ``[N, 3, S, S]`` (the tensor form of open_clip's eval transform).

    resize_mode "shortest" (open_clip's default): scale the shortest side to S, centre-crop S x S. "squash": scale both
    sides to S. "longest": scale the longest side to S and pad with fill_color. Square frames give the same in all.
    """
    size = int(cfg["size"])
    x = frames.to(device or frames.device).float().div_(255.0)
    h, w = x.shape[-2:]
    mode = cfg.get("interpolation", "bicubic")
    resize_mode = cfg.get("resize_mode", "shortest")
    if (h, w) != (size, size):
        if resize_mode == "squash" or h == w:
            out_hw = (size, size)
        elif resize_mode == "longest":
            s = size / max(h, w)
            out_hw = (max(1, round(h * s)), max(1, round(w * s)))
        else:  # torchvision's Resize(size): the short side becomes size, the long side int(size * long / short)
            long = int(size * max(h, w) / min(h, w))  # truncated, not rounded, as torchvision does
            out_hw = (size, long) if h <= w else (long, size)
        x = nn.functional.interpolate(x, size=out_hw, mode=mode, antialias=mode in ("bilinear", "bicubic"))
        x = x.clamp_(0.0, 1.0)  # bicubic overshoots; PIL's uint8 resize clamps too
        h, w = out_hw
        if resize_mode == "longest" and (h, w) != (size, size):
            fill = float(cfg.get("fill_color", 0)) / 255.0
            canvas = x.new_full((x.shape[0], 3, size, size), fill)
            top, left = (size - h) // 2, (size - w) // 2
            canvas[..., top : top + h, left : left + w] = x
            x = canvas
        elif (h, w) != (size, size):
            top, left = int(round((h - size) / 2.0)), int(round((w - size) / 2.0))
            x = x[..., top : top + size, left : left + size]
    mean = torch.tensor(cfg["mean"], device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(cfg["std"], device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def class_logits(
    image: torch.Tensor, text: torch.Tensor, logit_scale: torch.Tensor, logit_bias: torch.Tensor | None = None
) -> torch.Tensor:
    """CLIP's class logits ``[N, C]``: exp(logit_scale) * cos(image_n, text_c), plus logit_bias when the model has one.

    ``logit_scale`` is the model's parameter (the log of the temperature), used as it is: open_clip's training loop
    keeps it at most ln 100 by clamping the parameter itself, and a fine-tuned checkpoint stores whatever value
    fine-tuning reached, so clamping here would make RL see another softmax than fine-tuning did.
    """
    out = logit_scale.exp() * nn.functional.normalize(image, dim=-1) @ nn.functional.normalize(text, dim=-1).T
    return out + logit_bias if logit_bias is not None else out


def text_feature(
    image: torch.Tensor,
    text: torch.Tensor,
    logit_scale: torch.Tensor,
    logit_bias: torch.Tensor | None = None,
    kind: str = "similarity",
    stats: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """The 50 class-prompt features ``[N, C]`` of image features ``[N, E]`` and raw text features ``[C, E]``.

    kind: similarity (``image @ text.T``, nothing normalised), logits (:func:`class_logits`), softmax (of the
    logits over the classes) or standardised (the softmax minus ``stats[0]``, over ``stats[1]``, per class).
    """
    if kind == "similarity":
        return image @ text.T
    logits = class_logits(image, text, logit_scale, logit_bias)
    if kind == "logits":
        return logits
    probs = torch.softmax(logits, dim=-1)
    if kind == "softmax":
        return probs
    if kind == "standardised":
        if stats is None:
            raise ValueError("the standardised text feature needs the train-split mean and std of each class")
        mean, std = stats
        return (probs - mean) / std
    raise ValueError(f"unknown text feature {kind!r}")


def class_prompts(classes: Sequence[str] | None = None, template: str = "a photo of a {}") -> list[str]:
    """The text prompts, one per class in order (default: the 50 COLMAN classes, colman.classes.prompts)."""
    if classes is None or tuple(classes) == CLASSES:
        return prompts(template)
    return [template.format(prompt_name(c)) for c in classes]


class ClipEncoder(Encoder):
    """Frozen open_clip image encoder: uint8 ``[N, 3, H, W]`` -> ``[N, embed_dim]`` or ``[N, n_classes]`` (text)."""

    frozen = True

    def __init__(
        self,
        loaded: LoadedClip,
        *,
        text: bool = False,
        cache_size: int = 65536,
        classes: Sequence[str] | None = None,
        text_feature: str = "similarity",
    ) -> None:
        super().__init__()
        object.__setattr__(self, "_clip", loaded.model)  # hidden from parameters()/state_dict() on purpose
        self.model_name = loaded.model_name
        self.origin = dict(loaded.origin)
        self.preprocess_cfg = dict(loaded.preprocess)
        self.prompt_template = loaded.prompt_template
        self.text = text
        self.text_feature = text_feature if text else None
        self.input_size = int(self.preprocess_cfg["size"])
        self.cache = EmbeddingCache(cache_size)
        self._fingerprint: str | None = None
        self.classes = tuple(classes) if classes is not None else CLASSES
        self.prompts = class_prompts(self.classes, self.prompt_template)
        with torch.no_grad():
            probe = torch.zeros(1, 3, self.input_size, self.input_size)
            image_dim = int(self._clip.encode_image(probe).shape[-1])
            if text:
                import open_clip  # start-up time: open_clip (and torch) load only for CLIP

                tokens = open_clip.get_tokenizer(self.model_name)(self.prompts)
                feats = self._clip.encode_text(tokens).float()  # raw: similarity reads them unnormalised
            else:
                feats = torch.zeros(0, image_dim)
            mean, std = _text_stats(loaded, text_feature, len(self.prompts)) if text else (None, None)
            scale = getattr(self._clip, "logit_scale", None)
            bias = getattr(self._clip, "logit_bias", None)
            scale = scale.detach().float().reshape(()).clone() if scale is not None else torch.tensor(0.0)
            bias = bias.detach().float().reshape(()).clone() if bias is not None else torch.tensor(0.0)
        self.register_buffer("text_features", feats, persistent=False)  # [n_classes, E] raw, computed once
        self.register_buffer("text_mean", mean, persistent=False)  # standardised only: [n_classes] train-split stats
        self.register_buffer("text_std", std, persistent=False)
        self.register_buffer("logit_scale", scale, persistent=False)  # the log-scale parameter, as class_logits wants
        self.register_buffer("logit_bias", bias, persistent=False)  # 0 for models without one
        self.image_dim = image_dim
        self.output_dim = len(self.prompts) if text else image_dim

    @property
    def clip_model(self) -> nn.Module:
        """The frozen open_clip model (not a registered submodule)."""
        return self._clip

    # The hidden CLIP must follow .to()/.cuda()/.share_memory(); the cache holds tensors of the old device.
    def _apply(self, fn: Any, recurse: bool = True) -> ClipEncoder:  # type: ignore[override]
        self.fingerprint()  # of the weights as loaded: a later .half()/.double() must not change the identity
        super()._apply(fn, recurse)
        self._clip._apply(fn)
        self.cache.clear()
        return self

    def train(self, mode: bool = True) -> ClipEncoder:
        super().train(mode)
        self._clip.eval()  # frozen: dropout etc. always off
        return self

    def _encode(self, frames: torch.Tensor) -> torch.Tensor:
        device = self.text_features.device
        with torch.no_grad():
            dtype = next(self._clip.parameters()).dtype  # follows .half()/.double() of the policy
            x = clip_preprocess(frames, self.preprocess_cfg, device).to(dtype)
            img = self._clip.encode_image(x).float()
            if not self.text:
                return img
            stats = (self.text_mean, self.text_std) if self.text_mean is not None else None
            return text_feature(img, self.text_features.float(), self.logit_scale.float(), self.logit_bias.float(),
                                str(self.text_feature), stats)  # fmt: skip

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.cache.lookup(frames, self._encode).to(self.text_features.device)

    def fingerprint(self) -> str:
        """blake2b of the CLIP weights as loaded: a policy checkpoint checks that its rebuilt encoder is the same
        network. Taken before the first dtype or device change (see ``_apply``), so a ``.half()`` policy keeps it."""
        if self._fingerprint is None:
            h = hashlib.blake2b(digest_size=16)
            for name, t in sorted(self._clip.state_dict().items()):
                h.update(name.encode())
                h.update(t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
            self._fingerprint = h.hexdigest()
        return self._fingerprint

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            **self.origin,
            "open_clip_model": self.model_name,
            "text": self.text,
            **({"text_feature": self.text_feature} if self.text else {}),
            "prompt_template": self.prompt_template,
            "n_prompts": len(self.prompts),
        }


def build_clip_encoder(
    model_name: str = "ViT-B-32",
    pretrained: str = "none",
    checkpoint: str | None = None,
    *,
    text: bool = False,
    cache_size: int = 65536,
    classes: Sequence[str] | None = None,
    text_feature: str = "similarity",
) -> ClipEncoder:
    """Load the open_clip model (see clip_load.load_clip) and wrap it as a frozen encoder."""
    loaded = load_clip(model_name, pretrained, checkpoint)
    return ClipEncoder(loaded, text=text, cache_size=cache_size, classes=classes, text_feature=text_feature)


def _text_stats(loaded: LoadedClip, kind: str, n: int) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """The standardised feature's per-class train-split mean and std, from the fine-tuned checkpoint."""
    if kind != "standardised":
        return None, None
    stats = (loaded.text_stats or {}).get("softmax")
    where = loaded.origin.get("clip_checkpoint") or loaded.origin.get("clip_pretrained") or loaded.model_name
    if not stats and loaded.interrupted:
        raise CheckpointError(
            f"--text-feature standardised needs the train-split statistics that colman finetune-clip stores at its "
            f"end, and {where} was saved by an interrupted run (its best epoch so far); run finetune-clip to the "
            "end, or pass another --text-feature"
        )
    if not stats:
        raise CheckpointError(
            f"--text-feature standardised needs the train-split statistics that colman finetune-clip stores, and "
            f"{where} has none (written before they were); fine-tune again, or pass another --text-feature"
        )
    mean, std = (torch.as_tensor(stats[k], dtype=torch.float32).reshape(-1) for k in ("mean", "std"))
    if mean.numel() != n or std.numel() != n or not bool((std > 0).all()):
        raise CheckpointError(f"the text-feature statistics in {where} do not fit its {n} prompts; fine-tune again")
    return mean, std
