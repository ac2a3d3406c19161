"""Policy checkpoints that describe themselves: the weights plus everything needed to rebuild the model.

The model payload below is the one record of a model colman writes: a policy file on its own
(:func:`save_model_checkpoint`) and the ``policy`` entry of a training checkpoint (:mod:`colman.rl.checkpoint` adds
the optimiser, counters, ledger and RNG states around it), so :func:`load_model_checkpoint` reads either.

File layout (``torch.save`` of a dict, written atomically, read with ``weights_only=True``)::

    format: "colman-policy", version: 1
    architecture: int                        ARCHITECTURE: which network a model config builds (see below)
    model_config: ModelConfig.to_dict()      the [model] section it was built from
    n_agents, n_actions, cnn_channels        resolved sizes (the marginal width is stored, not re-searched)
    encoder: {...}                           encoder.describe(): for CLIP its model name and weight origin
    clip_fingerprint: str | None             blake2b of the frozen CLIP's weights (CLIP itself is not stored)
    goal: {...}                              goal-conditioned models only: policies/goal.py's description, with
                                             the digest of the CLIP prompt embeddings (text goals)
    state_dict: {...}                        trainable weights only
    extra: {...}                             a policy file only: the caller's (tensors, numbers, strings ...)

``architecture`` changes whenever the same config starts to build a different network (other layers, activations or
initialisation); a checkpoint without it or with another one is refused with one line instead of loading weights
into a network they were not trained in. 1 (unrecorded): colman 0.1.0. 2: the belief MLPs end in ReLU, the
reference initialisation, the central model carries its post-MLP belief and adds the outer product of its marginal
logits, the marginal CNN width is Cordial Sync's least upper bound (65 channels for m = 2).

``extra`` may hold only tensors, dicts, lists, tuples, strings, numbers, booleans and None, so that loading never
needs to unpickle arbitrary objects.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from colman.config.model import ModelConfig
from colman.errors import CheckpointError, ColmanError
from colman.policies.model import PolicyModel
from colman.policies.registry import build_model
from colman.tracking.atomic import atomic_torch_save

FORMAT = "colman-policy"
VERSION = 1
TRAIN_FORMAT = "colman-train-checkpoint"  # colman.rl.checkpoint's files, whose "policy" entry is a model payload
ARCHITECTURE = 2
ARCHITECTURE_CHANGE = (
    "its models matched the reference code (belief ReLU, initialisation, central state, marginal width)"
)
LAST_OLD_RELEASE = {1: "0.1.0"}  # architecture -> the last colman release that builds it
_SAFE_SCALARS = (str, int, float, bool, type(None))


def _check_safe(obj: Any, where: str = "extra") -> None:
    """Refuse what torch.load(weights_only=True) could not read back."""
    if isinstance(obj, (*_SAFE_SCALARS, torch.Tensor, torch.dtype, torch.device, torch.Size)):
        return
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, str | int):
                raise TypeError(f"checkpoint {where} has a key of type {type(k).__name__}; use str or int keys")
            _check_safe(v, f"{where}[{k!r}]")
        return
    if isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _check_safe(v, f"{where}[{i}]")
        return
    raise TypeError(f"checkpoint {where} is a {type(obj).__name__}; store tensors, dicts, lists, strings or numbers")


def check_architecture(payload: dict[str, Any], where: str) -> None:
    """Refuse (CheckpointError, one line) a payload whose network is not the one this colman builds."""
    have = payload.get("architecture", 1)
    if have == ARCHITECTURE:
        return
    if isinstance(have, int) and have > ARCHITECTURE:
        raise CheckpointError(f"{where} was written by a newer colman (architecture {have}); upgrade colman")
    old = LAST_OLD_RELEASE.get(have, "0.1.0") if isinstance(have, int) else "0.1.0"
    raise CheckpointError(
        f"{where} was written by colman before {ARCHITECTURE_CHANGE} (architecture {have}, this colman builds "
        f"{ARCHITECTURE}); retrain or use colman {old}"
    )


def clip_fingerprint(model: nn.Module) -> str | None:
    """blake2b of a frozen CLIP encoder's weights (which checkpoints do not hold), or None for other encoders."""
    fp = getattr(getattr(model, "encoder", None), "fingerprint", None)
    return fp() if callable(fp) else None


def check_clip(model: nn.Module, payload: dict[str, Any], where: str) -> None:
    """The model rebuilt from a payload must have the frozen CLIP (and, for a goal from CLIP's text tower, the
    prompt embeddings) it was trained with: the CLIP weights come from the file or tag its model config names, and
    if that file was replaced since, the policy would silently read other features. Payloads from before the
    fingerprints were stored pass."""
    want = payload.get("clip_fingerprint")
    if want and clip_fingerprint(model) != want:
        m = payload.get("model_config") or {}
        source = m.get("clip_checkpoint") or f"--clip-pretrained {m.get('clip_pretrained')}"
        raise CheckpointError(
            f"{where} was trained with other CLIP weights than {source} holds now; pass the original "
            "--clip-checkpoint/--clip-pretrained, or restore the CLIP file it was trained with"
        )
    want_text = (payload.get("goal") or {}).get("text_digest")
    have_text = ((getattr(model, "build_info", None) or {}).get("goal") or {}).get("text_digest")
    if want_text and have_text != want_text:
        raise CheckpointError(
            f"{where}: the CLIP text tower rebuilt for the goal embedding is not the one the policy was trained "
            "with (other prompt embeddings); pass the original --clip-checkpoint/--clip-pretrained"
        )


def model_payload(model: PolicyModel, cfg: ModelConfig | None = None) -> dict[str, Any]:
    """The model part of a checkpoint (to embed in a larger checkpoint, or to save with save_model_checkpoint)."""
    info = model.build_info
    if not info:
        raise ValueError("model was not built by colman.policies.build_model; it has no build_info to record")
    config = cfg.to_dict() if cfg is not None else dict(info["model_config"])
    out = {
        "format": FORMAT,
        "version": VERSION,
        "architecture": ARCHITECTURE,
        "model_config": config,
        "n_agents": int(info["n_agents"]),
        "n_actions": int(info["n_actions"]),
        "cnn_channels": int(info["cnn_channels"]),
        "encoder": dict(info["encoder"]),
        "clip_fingerprint": clip_fingerprint(model),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    if "goal" in info:  # a goal-conditioned model (policies/goal.py): its text table is rebuilt, so record it
        out["goal"] = dict(info["goal"])
    return out


def save_model_checkpoint(
    path: str | os.PathLike[str],
    model: PolicyModel,
    cfg: ModelConfig | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``path`` atomically (a crash leaves the old file or the new one). Returns the path."""
    payload = model_payload(model, cfg)
    payload["extra"] = dict(extra or {})
    _check_safe(payload["extra"])
    atomic_torch_save(payload, path)
    return Path(path)


def _read(path: Path) -> dict[str, Any]:
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path} is a folder, not a checkpoint file; pass the .pt file inside it")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist; check the path")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated zip, wrong file, unsafe pickle: all one answer for the user
        kind = type(e).__name__
        raise CheckpointError(
            f"checkpoint {path} is corrupt or not a colman checkpoint ({kind}); use another file"
        ) from None
    if isinstance(payload, dict) and payload.get("format") == TRAIN_FORMAT and isinstance(payload.get("policy"), dict):
        payload = {**payload["policy"], "extra": {}}  # a training checkpoint: the model payload inside it
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(
            f"{path} is not a colman policy checkpoint (no format {FORMAT!r}); use one from colman train"
        )
    if payload.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path} has version {payload.get('version')}; this colman reads {VERSION}")
    return payload


def model_from_payload(
    payload: dict[str, Any],
    *,
    overrides: dict[str, Any] | None = None,
    check_encoder: bool = True,
    where: str = "checkpoint",
) -> tuple[PolicyModel, ModelConfig]:
    """Rebuild the model a payload describes and load its weights (bit-exact)."""
    check_architecture(payload, where)
    try:
        cfg = ModelConfig.from_recorded(payload["model_config"], **(overrides or {}))
        model = build_model(cfg, payload["n_agents"], payload["n_actions"], cnn_channels=payload["cnn_channels"] or 0)
    except KeyError as e:
        raise CheckpointError(f"{where} lacks {e.args[0]!r}; it is incomplete or from another tool") from None
    except ColmanError as e:
        if isinstance(e, CheckpointError):
            raise
        raise CheckpointError(f"{where} cannot be rebuilt: {e}") from None
    try:
        model.load_state_dict(payload["state_dict"], strict=True)
    except (RuntimeError, KeyError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{where} weights do not fit the model it describes: {first[:200]}") from None
    if check_encoder:
        check_clip(model, payload, where)
    return model, cfg


def load_model_checkpoint(
    path: str | os.PathLike[str], *, overrides: dict[str, Any] | None = None, check_encoder: bool = True
) -> tuple[PolicyModel, ModelConfig, dict[str, Any]]:
    """Read a checkpoint -> (model, its ModelConfig, extra). Problems raise CheckpointError with one line.

    overrides: ModelConfig fields to change on rebuild, e.g. ``{"clip_checkpoint": new_path}`` after moving files
    or ``{"cache_size": 0}``; changing the architecture makes the weights not fit (CheckpointError).
    """
    p = Path(path)
    payload = _read(p)
    model, cfg = model_from_payload(payload, overrides=overrides, check_encoder=check_encoder, where=f"checkpoint {p}")
    return model, cfg, dict(payload.get("extra") or {})
