"""Policy models: TBONE communication core, marginal / SYNC / central heads, the registry and checkpoints.

``build_model(cfg)`` builds what ``--encoder``, ``--text`` and ``--head`` describe; the functions of
:mod:`colman.policies.distributions` turn its output into the quantities the losses and samplers use.
"""

from colman.policies.checkpoint import load_model_checkpoint, model_from_payload, model_payload, save_model_checkpoint
from colman.policies.distributions import (
    PolicyOutput,
    Sampled,
    agent_sample,
    draw_component,
    entropy,
    joint_entropy,
    joint_log_prob,
    joint_log_probs,
    joint_probs,
    log_marginals,
    log_prob,
    marginals,
    sample,
    shared_seed,
)
from colman.policies.model import PolicyModel, detach_state, reset_state
from colman.policies.registry import build_model, count_parameters, parameter_table, register_encoder, register_head

__all__ = [
    "PolicyModel",
    "PolicyOutput",
    "Sampled",
    "agent_sample",
    "build_model",
    "count_parameters",
    "detach_state",
    "draw_component",
    "entropy",
    "joint_entropy",
    "joint_log_prob",
    "joint_log_probs",
    "joint_probs",
    "load_model_checkpoint",
    "log_marginals",
    "log_prob",
    "marginals",
    "model_from_payload",
    "model_payload",
    "parameter_table",
    "register_encoder",
    "register_head",
    "reset_state",
    "sample",
    "save_model_checkpoint",
    "shared_seed",
]
