"""Typed configs, one per concern. See :mod:`colman.config.core` for the machinery."""

from colman.config.collect import CollectConfig
from colman.config.core import ConfigBase, build_configs, dump_toml, load_config_file, option
from colman.config.eval import EvalConfig
from colman.config.finetune import FinetuneConfig
from colman.config.hpc import HpcConfig
from colman.config.model import ModelConfig
from colman.config.record import RecordConfig
from colman.config.run import EmissionsConfig, RunConfig
from colman.config.sim import SimConfig
from colman.config.task import TaskConfig
from colman.config.train import A3CConfig, DaggerConfig

__all__ = [
    "A3CConfig",
    "CollectConfig",
    "ConfigBase",
    "DaggerConfig",
    "EmissionsConfig",
    "EvalConfig",
    "FinetuneConfig",
    "HpcConfig",
    "ModelConfig",
    "RecordConfig",
    "RunConfig",
    "SimConfig",
    "TaskConfig",
    "build_configs",
    "dump_toml",
    "load_config_file",
    "option",
]
