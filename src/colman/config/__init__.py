"""Typed configs, one per concern. See :mod:`colman.config.core` for the machinery."""

from colman.config.core import ConfigBase, build_configs, dump_toml, load_config_file, option
from colman.config.model import ModelConfig
from colman.config.run import EmissionsConfig, RunConfig
from colman.config.sim import SimConfig
from colman.config.task import TaskConfig
from colman.config.train import A3CConfig, DaggerConfig

__all__ = [
    "A3CConfig",
    "ConfigBase",
    "DaggerConfig",
    "EmissionsConfig",
    "ModelConfig",
    "RunConfig",
    "SimConfig",
    "TaskConfig",
    "build_configs",
    "dump_toml",
    "load_config_file",
    "option",
]
