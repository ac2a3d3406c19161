"""Where a CLIP encoder's weights come from: none | an open_clip tag | a local file | a colman fine-tuned checkpoint.

Nothing is downloaded unless the user names an open_clip tag (``--clip-pretrained openai``); offline, that fails with
one line saying it needs internet or a local file. Random initialisation (``none``) is seeded with a fixed seed, so a
policy trained on a random CLIP can be rebuilt exactly from its checkpoint; building never consumes the caller's RNG.

The colman fine-tuned checkpoint (written by ``colman finetune-clip``) is a ``torch.save`` dict loadable with
``weights_only=True`` holding:

    "open_clip_model": str             open_clip model name (a built-in or registered config), e.g. "ViT-B-32"
    "state_dict": dict[str, Tensor]    the full open_clip model's weights (a leading "module." is stripped)
    "preprocess": dict (optional)      overrides of open_clip's preprocess cfg: size, mean, std, interpolation,
                                       resize_mode
    "prompt_template": str (optional)  the prompt wording used in fine-tuning (default "a photo of a {}")
    "open_clip_config": dict (optional) the open_clip model config; registered under the model name when that
                                       name is unknown here (so a checkpoint of a custom config is self-contained)
    "text_feature_stats": dict (optional) per text feature ("softmax", ...) the per-class mean and std over the
                                       train split, as tensors [50] ("mean", "std"), and "frames": the count;
                                       ``--text-feature standardised`` reads the softmax's
    "complete": bool (optional)        False in an interim save (an interrupted run's best epoch so far, no
                                       statistics); absent in files written before the flag

Other keys are ignored. ``colman finetune-clip`` writes these files and continues from them through this module
(:func:`colman_model`, :func:`preprocess_record`, :func:`register_model_config`): one reader for both.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from colman.errors import CheckpointError, ConfigError, DataError

CLIP_INIT_SEED = 0  # random-init CLIP ("none") is always the same network, so checkpoints can rebuild it
DEFAULT_TEMPLATE = "a photo of a {}"
_WEIGHT_SUFFIXES = (".pt", ".pth", ".bin", ".ckpt", ".safetensors", ".npz", ".npy")


@dataclass
class LoadedClip:
    """An open_clip model with what the encoder needs to use it."""

    model: nn.Module
    model_name: str
    source: str  # "none" | "tag" | "file" | "colman"
    preprocess: dict[str, Any]
    prompt_template: str = DEFAULT_TEMPLATE
    origin: dict[str, Any] = field(default_factory=dict)  # how to rebuild: strings only
    #: a fine-tuned checkpoint's train-split statistics of the text features ({"softmax": {"mean", "std"}, ...})
    text_stats: dict[str, Any] | None = None
    #: a fine-tuned checkpoint saved by an interrupted colman finetune-clip (its best epoch so far, no statistics)
    interrupted: bool = False


def _open_clip() -> Any:
    import open_clip  # imported lazily: a CNN-only run never pays for it

    return open_clip


@contextlib.contextmanager
def _quiet_and_seeded(seed: int) -> Iterator[None]:
    """Build under a fixed seed without touching the caller's RNG; hide open_clip's log lines (its 'initialized
    randomly' warning, its failed-download error: the caller raises one ColmanError line instead)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        previous = logging.root.manager.disable
        # ERROR too: open_clip logs a failed download before raising, and colman turns that into its own one line
        logging.disable(logging.ERROR)
        try:
            yield
        finally:
            logging.disable(previous)


def _check_model_name(name: str) -> None:
    oc = _open_clip()
    if name.startswith("hf-hub:") or name in oc.list_models():
        return
    raise ConfigError(
        f"unknown open_clip model {name!r}; pass --clip-model with a name from open_clip.list_models() "
        "(e.g. ViT-B-32) or register a config with open_clip.add_model_config"
    )


_registered_dir: Path | None = None


def register_model_config(name: str, cfg: dict[str, Any]) -> None:
    """Make an open_clip config known as ``name`` (written to a private temp dir, then open_clip.add_model_config)."""
    global _registered_dir
    oc = _open_clip()
    if name in oc.list_models():
        return
    if not all(k in cfg for k in ("embed_dim", "vision_cfg", "text_cfg")):
        raise CheckpointError(f"the open_clip_config stored for {name!r} is not an open_clip model config")
    if _registered_dir is None:
        _registered_dir = Path(tempfile.mkdtemp(prefix="colman-open-clip-"))
    path = _registered_dir / f"{name}.json"
    path.write_text(json.dumps(cfg))
    oc.add_model_config(path)


def read_colman_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The colman fine-tune dict stored at ``path``, or None when the file holds plain open_clip weights."""
    p = Path(path)
    if p.suffix in (".safetensors", ".npz", ".npy"):
        return None
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # not a torch zip file at all: let open_clip try its own formats
        return None
    if isinstance(obj, dict) and "open_clip_model" in obj and "state_dict" in obj:
        return obj
    return None


def preprocess_cfg(model: nn.Module, override: dict[str, Any] | None = None) -> dict[str, Any]:
    """The model's preprocessing (open_clip's cfg, with a checkpoint's overrides): what ``clip_preprocess`` reads."""
    cfg = dict(_open_clip().get_model_preprocess_cfg(model))
    if override:
        unknown = set(override) - {"size", "mean", "std", "interpolation", "resize_mode", "mode", "fill_color"}
        if unknown:
            raise CheckpointError(f"CLIP checkpoint 'preprocess' has unknown keys {sorted(unknown)}")
        cfg.update(override)
    size = cfg.get("size", 224)
    cfg["size"] = int(size if isinstance(size, int) else size[0])
    cfg["mean"] = tuple(float(v) for v in cfg["mean"])
    cfg["std"] = tuple(float(v) for v in cfg["std"])
    cfg.setdefault("interpolation", "bicubic")
    cfg.setdefault("resize_mode", "shortest")
    return cfg


def preprocess_record(model: nn.Module) -> dict[str, Any]:
    """The checkpoint's ``preprocess`` entry for ``model`` (what ``colman finetune-clip`` writes): plain values."""
    cfg = preprocess_cfg(model)
    return {
        "size": cfg["size"],
        "mean": list(cfg["mean"]),
        "std": list(cfg["std"]),
        "interpolation": str(cfg["interpolation"]),
        "resize_mode": str(cfg["resize_mode"]),
    }


def _strip_module(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    if sd and all(k.startswith("module.") for k in sd):
        return {k[len("module.") :]: v for k, v in sd.items()}
    return sd


def load_clip(model_name: str, pretrained: str = "none", checkpoint: str | None = None) -> LoadedClip:
    """Create the open_clip model (frozen, eval mode) from the user's choice of weights.

    checkpoint: a colman fine-tuned checkpoint; it names its own model, so ``model_name``/``pretrained`` are ignored.
    pretrained: "none", an open_clip tag (downloads if not cached), or a local file (open_clip weights or a colman
    fine-tuned checkpoint).
    """
    oc = _open_clip()
    if checkpoint:
        return _load_colman(checkpoint)
    p = (pretrained or "none").strip()
    if p.lower() in ("", "none"):
        _check_model_name(model_name)
        with _quiet_and_seeded(CLIP_INIT_SEED):
            model = oc.create_model(model_name, pretrained=None)
        origin = {"clip_model": model_name, "clip_pretrained": "none"}
        return _finish(LoadedClip(model, model_name, "none", preprocess_cfg(model), origin=origin))
    if os.path.isfile(p):
        if read_colman_checkpoint(p) is not None:
            return _load_colman(p)
        _check_model_name(model_name)
        try:
            with _quiet_and_seeded(CLIP_INIT_SEED):
                model = oc.create_model(model_name, pretrained=p)
        except Exception as e:  # open_clip raises RuntimeError/KeyError/... for a file that does not fit
            text = str(e).strip().splitlines()[0] if str(e).strip() else ""
            first = f"{type(e).__name__}: {text}" if text else type(e).__name__  # a bare KeyError reads "174812789"
            raise DataError(f"could not load CLIP weights for {model_name} from {p}: {first[:200]}") from None
        origin = {"clip_model": model_name, "clip_pretrained": str(Path(p).resolve())}
        return _finish(LoadedClip(model, model_name, "file", preprocess_cfg(model), origin=origin))
    if os.sep in p or p.endswith(_WEIGHT_SUFFIXES):
        raise ConfigError(f"CLIP weights file {p} does not exist; check --clip-pretrained (none, a tag, or a file)")
    _check_model_name(model_name)
    tags = oc.list_pretrained_tags_by_model(model_name)
    if p not in tags:
        shown = ", ".join(tags[:8]) + (", ..." if len(tags) > 8 else "") if tags else "none"
        raise ConfigError(
            f"{p!r} is not an open_clip tag for {model_name} (tags: {shown}); pass --clip-pretrained none, a tag, "
            "or a local weights file"
        )
    try:
        with _quiet_and_seeded(CLIP_INIT_SEED):
            model = oc.create_model(model_name, pretrained=p)
    except RuntimeError as e:
        if "download" in str(e).lower():
            raise DataError(
                f"CLIP weights {model_name}/{p} are not cached and could not be downloaded: this needs internet "
                "(fetch them once where there is internet) or pass --clip-pretrained PATH to a local weights file"
            ) from None
        raise
    origin = {"clip_model": model_name, "clip_pretrained": p}
    return _finish(LoadedClip(model, model_name, "tag", preprocess_cfg(model), origin=origin))


def colman_model(path: str | os.PathLike[str]) -> tuple[nn.Module, dict[str, Any]]:
    """The open_clip model a colman fine-tuned checkpoint holds, trainable (:func:`load_clip` freezes it; fine-tuning
    continues from it) -> (model, the checkpoint dict). Its config is registered first when it stores one."""
    oc = _open_clip()
    if not os.path.isfile(path):
        raise ConfigError(f"CLIP checkpoint {path} does not exist; check --clip-checkpoint")
    ck = read_colman_checkpoint(path)
    if ck is None:
        raise CheckpointError(
            f"{path} is not a colman finetune-clip checkpoint (needs keys 'open_clip_model' and 'state_dict'); "
            "pass plain open_clip weights with --clip-pretrained instead"
        )
    name = str(ck["open_clip_model"])
    if isinstance(ck.get("open_clip_config"), dict):
        register_model_config(name, dict(ck["open_clip_config"]))
    _check_model_name(name)
    with _quiet_and_seeded(CLIP_INIT_SEED):
        model = oc.create_model(name, pretrained=None)
    try:
        model.load_state_dict(_strip_module(dict(ck["state_dict"])), strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0]
        raise CheckpointError(f"CLIP checkpoint {path} does not fit open_clip model {name}: {first[:200]}") from None
    return model, ck


def _load_colman(path: str) -> LoadedClip:
    model, ck = colman_model(path)
    name = str(ck["open_clip_model"])
    template = str(ck.get("prompt_template") or DEFAULT_TEMPLATE)
    pre = preprocess_cfg(model, ck.get("preprocess"))
    origin = {"clip_model": name, "clip_checkpoint": str(Path(path).resolve())}
    stats = ck.get("text_feature_stats") if isinstance(ck.get("text_feature_stats"), dict) else None
    interrupted = ck.get("complete") is False  # absent in checkpoints written before the flag: complete ones
    return _finish(LoadedClip(model, name, "colman", pre, prompt_template=template, origin=origin, text_stats=stats,
                              interrupted=interrupted))  # fmt: skip


def _finish(loaded: LoadedClip) -> LoadedClip:
    """Freeze: eval mode, no gradients (CLIP is never trained during RL)."""
    loaded.model.eval()
    for prm in loaded.model.parameters():
        prm.requires_grad_(False)
    return loaded
