"""Training checkpoints: the model payload, optimiser, counters, configs and RNG states in one file, written atomically.

Layout of ``runs/<name>/checkpoints/``: ``last.pt`` (what ``--resume`` reads; replaced atomically each time) and
``ep<episodes>.pt`` (one per ``--checkpoint-every`` episodes and at the end; ``colman eval --checkpoint`` reads
any of them). Each file is a plain dict of tensors, numbers, strings, lists and dicts, so it loads with
``torch.load(weights_only=True)``::

    format: "colman-train-checkpoint", version: 2
    policy: {...}        the model payload of colman.policies.checkpoint (architecture, model config, sizes, CLIP
                         fingerprint, goal, trainable weights); the toy problem's model: architecture and weights
    problem: str         "furnlift" | "toy"
    optimizer, counters  the optimiser's state (None in an evaluation-only export), the counters and episode ledger
    configs: {...}       every section of the run (they rebuild the model and the environments)
    rng: {...}           the main process's RNG states (None in an export)

Version 1 (before the model payload was shared) kept the weights as ``model`` and the fingerprint beside them; it
is read as the same thing. A file whose network architecture is not the one this colman builds
(colman.policies.checkpoint.ARCHITECTURE) is refused on load with one line.
"""

from __future__ import annotations

import contextlib
import io
import os
import random
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from colman.config.core import ConfigBase
from colman.errors import CheckpointError
from colman.policies.checkpoint import ARCHITECTURE, TRAIN_FORMAT, check_architecture, check_clip, model_payload
from colman.policies.checkpoint import FORMAT as POLICY_FORMAT
from colman.policies.checkpoint import VERSION as POLICY_VERSION
from colman.tracking.atomic import atomic_write_bytes

FORMAT = TRAIN_FORMAT
VERSION = 2


def rng_states() -> dict[str, Any]:
    """The main process's RNG states in weights_only-safe types."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "python": [py_state[0], list(py_state[1]), py_state[2]],
    }


def set_rng_states(states: dict[str, Any] | None) -> None:
    if states is None:
        raise CheckpointError(
            "this checkpoint is an evaluation-only export (no optimiser or RNG states); resume from the run's own "
            "checkpoints/last.pt"
        )
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    np.random.set_state((n[0], np.asarray(n[1], dtype=np.uint32), n[2], n[3], n[4]))
    p = states["python"]
    random.setstate((p[0], tuple(p[1]), p[2]))


def trainable_state_dict(model: nn.Module) -> dict[str, torch.Tensor]:
    """The model's state without frozen parameters (a frozen CLIP is rebuilt from its config, not stored)."""
    frozen = {n for n, p in model.named_parameters() if not p.requires_grad}
    return {k: v.detach().clone() for k, v in model.state_dict().items() if k not in frozen}


def policy_payload(model: nn.Module) -> dict[str, Any]:
    """The ``policy`` entry: colman.policies' model payload (its trainable weights); a model colman.policies did not
    build (the toy problem's) has no build record: its architecture and weights only, the run's configs rebuild it."""
    if getattr(model, "build_info", None):
        out = model_payload(model)  # type: ignore[arg-type]
        out["state_dict"] = trainable_state_dict(model)
        return out
    return {"format": POLICY_FORMAT, "version": POLICY_VERSION, "architecture": ARCHITECTURE, "clip_fingerprint": None,
            "state_dict": trainable_state_dict(model)}  # fmt: skip


def save_checkpoint(
    paths: str | Path | list[Path],
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer | None,
    counters: dict[str, int],
    configs: Mapping[str, ConfigBase],
    problem: str,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint to each of ``paths`` atomically (temporary file, fsync, rename: never half-written)."""
    obj = {
        "format": FORMAT,
        "version": VERSION,
        "problem": problem,
        "policy": policy_payload(model),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "counters": dict(counters),
        "configs": {section: cfg.to_dict() for section, cfg in configs.items()},
        "rng": rng_states(),
        **(extra or {}),
    }
    buf = io.BytesIO()
    torch.save(obj, buf)
    targets = [Path(p) for p in (paths if isinstance(paths, list) else [paths])]
    atomic_write_bytes(targets[0], buf.getvalue())
    for target in targets[1:]:  # last.pt: the same file again, as a hard link (no second 70 MB copy)
        link_or_copy(targets[0], target, buf.getvalue())
    return targets[0]


def link_or_copy(source: Path, target: Path, data: bytes) -> None:
    """Make ``target`` a hard link to ``source``, replacing it atomically (a link made under a temporary name,
    then renamed over it); where the filesystem has no hard links, an atomic copy of ``data``.

    Checkpoint files are never written in place after they are made, so the two names always hold the same bytes.
    """
    tmp = Path(tempfile.mktemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))  # the name only
    try:
        os.link(source, tmp)
        os.replace(tmp, target)
    except OSError:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        atomic_write_bytes(target, data)


def export_eval_checkpoint(source: str | Path, target: str | Path) -> Path:
    """Write ``source`` (a checkpoint, run directory or last.pt) without its optimiser and RNG states: what
    ``colman eval --checkpoint`` needs, a fraction of the size (a version-1 source is written as version 2). It
    cannot be resumed from (``eval_only`` is set, and training refuses it)."""
    ck = load_checkpoint(source)
    ck.pop("path", None)
    ck.update(optimizer=None, rng=None, eval_only=True)
    buf = io.BytesIO()
    torch.save(ck, buf)
    atomic_write_bytes(target, buf.getvalue())
    return Path(target)


def check_encoder(model: nn.Module, ck: dict[str, Any]) -> None:
    """The model rebuilt from a checkpoint's configs must have the frozen CLIP it was trained with (see
    colman.policies.checkpoint.check_clip; checkpoints from before the fingerprint was stored pass)."""
    policy = dict(ck["policy"])
    policy.setdefault("model_config", (ck.get("configs") or {}).get("model") or {})  # names the CLIP source
    check_clip(model, policy, f"checkpoint {ck.get('path')}")


def restore_model(model: nn.Module, ck: dict[str, Any]) -> None:
    """Load a checkpoint's weights into the model rebuilt from its configs and check its CLIP (CheckpointError)."""
    load_model_weights(model, ck["policy"]["state_dict"], str(ck.get("path")))
    check_encoder(model, ck)


def _from_version_1(obj: dict[str, Any]) -> dict[str, Any]:
    """A version-1 file as version 2: its weights, architecture and CLIP fingerprint become the ``policy`` entry."""
    out = {k: v for k, v in obj.items() if k not in ("model", "architecture", "clip_fingerprint")}
    out["policy"] = {"format": POLICY_FORMAT, "version": POLICY_VERSION, "architecture": obj.get("architecture", 1),
                     "clip_fingerprint": obj.get("clip_fingerprint"), "state_dict": obj.get("model") or {}}  # fmt: skip
    out["version"] = VERSION
    return out


def _written_by_torch(path: Path) -> bool:
    """Whether a file starts the way torch.save's files do: a zip archive, or (before torch 1.6) a pickle."""
    with path.open("rb") as fh:
        head = fh.read(4)
    return head.startswith(b"PK\x03\x04") or head[:1] == b"\x80"


def is_policy_file(path: str | Path) -> bool:
    """Whether ``path`` is a file holding a colman policy: a training checkpoint (or its ``--export-policy`` copy) or
    a policy file of colman.policies (so a message can say what the file is when it is given as something else)."""
    p = Path(path).expanduser()
    if not p.is_file() or not _written_by_torch(p):
        return False
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True, mmap=True)  # mmap: no weights read
    except Exception:  # damaged, or another tool's: not a colman policy either way
        return False
    return isinstance(obj, dict) and obj.get("format") in (FORMAT, POLICY_FORMAT)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``; a missing, corrupt or foreign file is a CheckpointError."""
    p = Path(path)
    if p.is_dir():
        p = p / "checkpoints" / "last.pt" if (p / "checkpoints").is_dir() else p / "last.pt"
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p} does not exist; give a .pt file from runs/<name>/checkpoints/")
    if not _written_by_torch(p):
        raise CheckpointError(
            f"{p} is not a checkpoint (not a file torch.save wrote); give a .pt file from runs/<name>/checkpoints/ "
            "or a training run's name"
        )
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for damaged files
        raise CheckpointError(f"checkpoint {p} cannot be read ({type(e).__name__}); the file is damaged") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise CheckpointError(f"{p} is not a colman training checkpoint; give a file written by colman train")
    if obj.get("version", 0) > VERSION:
        raise CheckpointError(f"{p} was written by a newer colman (format {obj['version']}); upgrade colman")
    if obj.get("version", 1) < 2:
        obj = _from_version_1(obj)
    if not isinstance(obj.get("policy"), dict) or not isinstance(obj["policy"].get("state_dict"), dict):
        raise CheckpointError(f"checkpoint {p} has no policy weights; it is incomplete or from another tool")
    check_architecture(obj["policy"], f"checkpoint {p}")
    obj["path"] = str(p)
    return obj


def load_model_weights(model: nn.Module, state: dict[str, torch.Tensor], where: str) -> None:
    """Load trainable weights (frozen encoder parameters may be absent); a mismatch is a CheckpointError."""
    frozen = {n for n, p in model.named_parameters() if not p.requires_grad}
    try:
        missing, unexpected = model.load_state_dict(state, strict=False)
    except RuntimeError as e:  # shape mismatches
        first = str(e).strip().splitlines()[-1].strip()
        raise CheckpointError(f"checkpoint {where} does not fit the model ({first}); check the model config") from None
    missing = [k for k in missing if k not in frozen]
    if missing or unexpected:
        raise CheckpointError(
            f"checkpoint {where} does not fit the model ({len(missing)} missing, {len(unexpected)} unexpected "
            f"tensors, e.g. {(missing + unexpected)[0]}); it was trained with another model config"
        )
