"""Architectures are data: ``--encoder``, ``--text``, ``--head`` pick entries of two small registries.

``build_model(cfg)`` asks the encoder registry for the visual encoder and the head registry for the model built
around it. A new encoder or head is one ``register_encoder`` / ``register_head`` call (and its name added to the
choices of ModelConfig), without touching the trainer.

CNN width (``model.cnn_channels``; a positive value is used as given, 0 = automatic): SYNC uses Cordial Sync's 64
final channels, the central model 19, and the marginal model the least width in [64, 128] whose parameter count
reaches the 64-channel SYNC model's with the same m and comm, as Cordial Sync's marginal config finds it
(``binary_search_for_model_with_least_upper_bound_parameters`` between ``final_cnn_channels`` and twice it), so the
marginal model is never the smaller one. For the FurnLift default (m = 2) that is 65.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import torch

from colman.config.model import ModelConfig
from colman.encoders.base import Encoder
from colman.encoders.clip import build_clip_encoder
from colman.encoders.clip_load import load_clip
from colman.encoders.cnn import CNNEncoder
from colman.errors import ConfigError
from colman.policies.central import CENTRAL_CNN_CHANNELS, CentralPolicy
from colman.policies.goal import LearnedGoal, TextGoal, text_goal_table
from colman.policies.heads import MarginalHead, SyncHead
from colman.policies.model import PolicyModel, TBONEPolicy

SYNC_CNN_CHANNELS = 64

EncoderBuilder = Callable[[ModelConfig, int], Encoder]  # (cfg, cnn_channels) -> encoder
# (cfg, encoder, n_agents, n_actions, goal module or None)
HeadBuilder = Callable[[ModelConfig, Encoder, int, int, "torch.nn.Module | None"], PolicyModel]

ENCODERS: dict[str, EncoderBuilder] = {}
HEADS: dict[str, HeadBuilder] = {}


def register_encoder(name: str, builder: EncoderBuilder) -> None:
    ENCODERS[name] = builder


def register_head(name: str, builder: HeadBuilder) -> None:
    HEADS[name] = builder


def _cnn(cfg: ModelConfig, channels: int) -> Encoder:
    return CNNEncoder(channels)


def _clip(cfg: ModelConfig, channels: int) -> Encoder:
    return build_clip_encoder(
        cfg.clip_model,
        cfg.clip_pretrained,
        cfg.clip_checkpoint,
        text=cfg.text,
        cache_size=cfg.cache_size,
        text_feature=cfg.text_feature,
    )


def _marginal(cfg: ModelConfig, enc: Encoder, n_agents: int, n_actions: int, goal: Any = None) -> PolicyModel:
    return TBONEPolicy(enc, MarginalHead(n_actions), "marginal", n_agents=n_agents, comm=cfg.comm, goal=goal)


def _sync(cfg: ModelConfig, enc: Encoder, n_agents: int, n_actions: int, goal: Any = None) -> PolicyModel:
    if n_agents != 2:
        raise ConfigError(f"the SYNC head is built for 2 agents, got {n_agents}; use --head marginal")
    head = SyncHead(n_agents, n_actions, cfg.mixture, comm=cfg.comm)
    return TBONEPolicy(enc, head, "sync", n_agents=n_agents, comm=cfg.comm, goal=goal)


def _central(cfg: ModelConfig, enc: Encoder, n_agents: int, n_actions: int, goal: Any = None) -> PolicyModel:
    if n_agents != 2:
        raise ConfigError(f"the central head is built for 2 agents, got {n_agents}; use --head marginal")
    return CentralPolicy(enc, n_agents, n_actions, goal)


register_encoder("cnn", _cnn)
register_encoder("clip", _clip)
register_head("marginal", _marginal)
register_head("sync", _sync)
register_head("central", _central)


def count_parameters(model: torch.nn.Module) -> int:
    """Trainable policy parameters (a frozen CLIP is not part of the module tree, so it is never counted)."""
    return sum(p.numel() for p in model.parameters())


@functools.lru_cache(maxsize=64)
def _cnn_policy_params(head: str, channels: int, mixture: int, comm: bool, n_agents: int, n_actions: int) -> int:
    cfg = ModelConfig(encoder="cnn", head=head, mixture=mixture, comm=comm, cnn_channels=channels)
    with torch.device("meta"):  # sizes only: no memory, no init cost
        model = HEADS[head](cfg, CNNEncoder(channels), n_agents, n_actions, None)
    return count_parameters(model)


def least_upper_bound(size: Callable[[int], int], target: int, lower: int, upper: int) -> int:
    """The least c in [lower, upper] with ``size(c) >= target`` (``size`` non-decreasing); ``upper`` if none reaches.

    Cordial Sync's binary search: at the midpoint, an exact hit is the answer, a larger count keeps the lower half
    (midpoint included), a smaller one the upper half (midpoint excluded).
    """
    lo, hi = lower, upper
    while lo < hi:
        mid = (lo + hi) // 2
        got = size(mid)
        if got == target:
            return mid
        if got > target:
            hi = mid
        else:
            lo = mid + 1
    return lo


def matched_marginal_channels(cfg: ModelConfig, n_agents: int = 2, n_actions: int = 5) -> int:
    """Final CNN channels of the marginal model: the least width in [64, 128] reaching the SYNC model's count.

    SYNC exists for 2 agents only; with more agents there is nothing to match and Cordial Sync's 64 is used.
    """
    if n_agents != 2:
        return SYNC_CNN_CHANNELS
    target = _cnn_policy_params("sync", SYNC_CNN_CHANNELS, cfg.mixture, cfg.comm, n_agents, n_actions)

    def size(c: int) -> int:
        return _cnn_policy_params("marginal", c, 1, cfg.comm, n_agents, n_actions)

    return least_upper_bound(size, target, SYNC_CNN_CHANNELS, 2 * SYNC_CNN_CHANNELS)


def resolve_cnn_channels(cfg: ModelConfig, n_agents: int = 2, n_actions: int = 5) -> int:
    """The CNN's final channels for this config (0 when the encoder is not the CNN)."""
    if cfg.encoder != "cnn":
        return 0
    if cfg.cnn_channels:
        return cfg.cnn_channels
    if cfg.head == "marginal":
        return matched_marginal_channels(cfg, n_agents, n_actions)
    return CENTRAL_CNN_CHANNELS if cfg.head == "central" else SYNC_CNN_CHANNELS


def build_model(
    cfg: ModelConfig, n_agents: int = 2, n_actions: int = 5, *, cnn_channels: int | None = None
) -> PolicyModel:
    """The policy for ``cfg`` (``cnn_channels`` forces the CNN width; checkpoints pass the width they were built with).

    ``model.input_size`` says at what size the environment should render; ``model.build_info`` is what a checkpoint
    records to rebuild the same model.
    """
    if cfg.encoder not in ENCODERS:
        raise ConfigError(f"unknown encoder {cfg.encoder!r}; known: {', '.join(sorted(ENCODERS))}")
    if cfg.head not in HEADS:
        raise ConfigError(f"unknown head {cfg.head!r}; known: {', '.join(sorted(HEADS))}")
    channels = cnn_channels if cnn_channels is not None else resolve_cnn_channels(cfg, n_agents, n_actions)
    encoder = ENCODERS[cfg.encoder](cfg, channels)
    goal = build_goal(cfg, encoder)
    model = HEADS[cfg.head](cfg, encoder, n_agents, n_actions, goal)
    model.build_info = {
        "model_config": cfg.to_dict(),
        "n_agents": n_agents,
        "n_actions": n_actions,
        "cnn_channels": channels,
        "encoder": encoder.describe(),
        "parameters": count_parameters(model),
    }
    if goal is not None:
        model.build_info["goal"] = goal.describe()
    return model


def build_goal(cfg: ModelConfig, encoder: Encoder) -> torch.nn.Module | None:
    """The goal module of ``--goal-embedding`` (None: no goal input); see :mod:`colman.policies.goal`."""
    if cfg.goal_embedding == "none":
        return None
    if cfg.goal_embedding == "learned":
        return LearnedGoal()
    clip = getattr(encoder, "clip_model", None)
    if clip is not None:  # the CLIP encoder's own text tower
        return TextGoal(text_goal_table(clip, encoder.model_name, encoder.prompt_template))  # type: ignore[attr-defined]
    loaded = load_clip(cfg.clip_model, cfg.clip_pretrained, cfg.clip_checkpoint)  # for its text tower only
    return TextGoal(text_goal_table(loaded.model, loaded.model_name, loaded.prompt_template))


def parameter_table(n_agents: int = 2, n_actions: int = 5, mixture: int = 2, comm: bool = True) -> dict[str, int]:
    """Parameter counts of the CNN models (meta device: instant): {"marginal": .., "sync": .., "central": ..}."""
    base = ModelConfig(encoder="cnn", mixture=mixture, comm=comm)
    out = {}
    for head in ("marginal", "sync", "central"):
        cfg = base.replace(head=head)
        out[head] = _cnn_policy_params(head, resolve_cnn_channels(cfg, n_agents, n_actions), mixture, comm, n_agents,
                                       n_actions)  # fmt: skip
    return out
