"""Building the open_clip model to fine-tune: model name or config file, start weights.

A colman checkpoint to continue from is read by the encoders' loader (:mod:`colman.encoders.clip_load`), and
frames are preprocessed by the encoders' ``clip_preprocess``, so fine-tuning and RL see a checkpoint the same way.

``--pretrained openai`` is the only path that downloads (through open_clip / Hugging Face). Offline it fails at
once with one line: we check that the hub answers within a few seconds before handing over to open_clip, whose
own retries take ~49 s, and run the load with ``HF_HUB_OFFLINE=1`` when it does not (cached weights still load).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from torch import nn

from colman.encoders.clip_load import colman_model, read_colman_checkpoint
from colman.errors import ConfigError, DataError

#: Small open_clip configs shipped with colman (registered on first use): colman-clip-s (~21M parameters, 224 px,
#: for CPU fine-tuning runs) and colman-clip-tiny (64 px, for smoke tests).
PACKAGED_CONFIGS = Path(__file__).resolve().parent / "model_configs"
_packaged = False


def _oc() -> Any:
    global _packaged
    import open_clip  # start-up time: open_clip (and torch) load only for CLIP

    if not _packaged:
        open_clip.add_model_config(PACKAGED_CONFIGS)
        _packaged = True
    return open_clip


def resolve_model(spec: str) -> str:
    """An open_clip model name from ``--model``: a known name, or a JSON config file registered under its stem."""
    oc = _oc()
    p = Path(spec)
    if spec.endswith(".json"):
        if not p.is_file():
            raise ConfigError(f"model config file {spec} does not exist; pass --model NAME or an existing JSON file")
        try:
            cfg = json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ConfigError(f"model config file {spec} is not valid JSON ({e})") from None
        if not all(k in cfg for k in ("embed_dim", "vision_cfg", "text_cfg")):
            raise ConfigError(f"{spec} is not an open_clip model config (needs embed_dim, vision_cfg, text_cfg)")
        oc.add_model_config(p)
        return p.stem
    if spec not in oc.list_models():
        raise ConfigError(
            f"unknown open_clip model {spec!r}; pass --model with a name from open_clip.list_models() "
            "(e.g. ViT-B-32, ViT-S-32-alt) or a JSON model config file"
        )
    return spec


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)  # open_clip's "initialized randomly" warning is expected with none
    try:
        yield
    finally:
        logging.disable(previous)


def _hub_reachable(timeout: float = 3.0) -> bool:
    try:
        with socket.create_connection(("huggingface.co", 443), timeout=timeout):
            return True
    except OSError:
        return False


def build_model(spec: str, pretrained: str, seed: int) -> tuple[nn.Module, str, str]:
    """(model, open_clip model name, description of the start weights). Random init is seeded with ``seed``."""
    oc = _oc()
    pre = (pretrained or "none").strip()
    if pre.lower() == "none":
        name = resolve_model(spec)
        torch.manual_seed(seed)
        with _quiet():
            return oc.create_model(name, pretrained=None), name, "none"
    if os.path.isfile(pre):
        if read_colman_checkpoint(pre) is not None:  # continue from a colman checkpoint: it names its own model
            model, ck = colman_model(pre)
            return model, str(ck["open_clip_model"]), f"colman checkpoint {Path(pre).resolve()}"
        name = resolve_model(spec)
        try:
            with _quiet():
                return oc.create_model(name, pretrained=pre), name, f"file {Path(pre).resolve()}"
        except Exception as e:
            raise DataError(
                f"could not load open_clip weights for {name} from {pre}: {str(e).splitlines()[0][:200]}"
            ) from None
    if os.sep in pre or pre.endswith((".pt", ".pth", ".bin", ".safetensors", ".ckpt")):
        raise ConfigError(f"weights file {pre} does not exist; pass --pretrained none, openai or an existing file")
    name = resolve_model(spec)
    tags = oc.list_pretrained_tags_by_model(name)
    if pre not in tags:
        raise ConfigError(
            f"{pre!r} is not an open_clip tag for {name} (tags: {', '.join(tags) or 'none'}); pass --pretrained none or a file"
        )
    offline = os.environ.get("HF_HUB_OFFLINE", "") not in ("", "0") or not _hub_reachable()
    if offline and _weights_cached(name, pre) is False:
        raise DataError(_no_internet(name, pre))
    old = os.environ.get("HF_HUB_OFFLINE")
    if offline:
        os.environ["HF_HUB_OFFLINE"] = "1"  # load from the cache only; no minute of retries
    previous = logging.root.manager.disable
    logging.disable(logging.ERROR)  # open_clip logs the failed download itself; we say it in one line below
    try:
        return oc.create_model(name, pretrained=pre), name, f"open_clip {name}/{pre}"
    except Exception as e:
        if offline or "download" in str(e).lower():
            raise DataError(_no_internet(name, pre)) from None
        raise
    finally:
        logging.disable(previous)
        if old is None:
            os.environ.pop("HF_HUB_OFFLINE", None)
        else:
            os.environ["HF_HUB_OFFLINE"] = old


def _no_internet(name: str, tag: str) -> str:
    return (
        f"--pretrained {tag} needs internet to download the {name} weights (none cached, the hub is not reachable); "
        "run once where there is internet, or pass --pretrained PATH to a local weights file"
    )


def _weights_cached(name: str, tag: str) -> bool | None:
    """Whether open_clip's Hugging Face copy of the weights is in the local cache (None: cannot tell)."""
    try:
        from huggingface_hub import try_to_load_from_cache  # start-up time: loads only to look in the weights cache
        from open_clip.pretrained import get_pretrained_cfg  # start-up time: open_clip (and torch) load only for CLIP

        hub = (get_pretrained_cfg(name, tag) or {}).get("hf_hub")
        if not hub:
            return None
        parts = hub.strip("/").split("/")
        repo, files = (
            "/".join(parts[:2]),
            ([parts[2]] if len(parts) > 2 else ["open_clip_model.safetensors", "open_clip_pytorch_model.bin"]),
        )
        return any(isinstance(try_to_load_from_cache(repo, f), str) for f in files)
    except Exception:
        return None
