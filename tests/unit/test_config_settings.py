"""The per-command settings bundles: typed sections, the mapping view, defaults for missing sections."""

from __future__ import annotations

import pickle

import pytest

from colman.config import (
    A3CConfig,
    CollectConfig,
    DaggerConfig,
    EmissionsConfig,
    EvalConfig,
    FinetuneConfig,
    ModelConfig,
    RecordConfig,
    RunConfig,
    SimConfig,
    TaskConfig,
)
from colman.config.settings import CollectSettings, EvalSettings, FinetuneSettings, TrainSettings


def test_each_bundle_lists_its_commands_sections_in_help_order():
    # the order config.json, --print-config and --help use: changing it would change the files runs write
    assert TrainSettings.classes() == (
        RunConfig, SimConfig, TaskConfig, ModelConfig, A3CConfig, DaggerConfig, EmissionsConfig
    )  # fmt: skip
    assert EvalSettings.classes() == (RunConfig, SimConfig, TaskConfig, EvalConfig, RecordConfig, EmissionsConfig)
    assert CollectSettings.classes() == (RunConfig, SimConfig, CollectConfig, EmissionsConfig)
    assert FinetuneSettings.classes() == (RunConfig, FinetuneConfig, EmissionsConfig)
    for bundle in (TrainSettings, EvalSettings, CollectSettings, FinetuneSettings):
        assert list(bundle()) == [c.section for c in bundle.classes()]  # field name = the section's table name


def test_a_bundle_is_a_read_only_mapping_of_its_typed_sections():
    s = TrainSettings.from_configs({"train": A3CConfig(episodes=7), "run": RunConfig(seed=3)})
    assert s.train.episodes == 7 and s["train"] is s.train and s.run.seed == 3
    assert s.model == ModelConfig() and s.dagger == DaggerConfig()  # missing sections: their defaults
    assert len(s) == 7 and "sim" in s and s.get("eval") is None
    assert dict(s)["task"] is s.task
    with pytest.raises(KeyError):
        s["eval"]
    with pytest.raises(AttributeError):
        s.train = A3CConfig()  # type: ignore[misc]  # frozen: a changed section is a new bundle
    again = s.replace(train=s.train.replace(episodes=9))
    assert again.train.episodes == 9 and s.train.episodes == 7 and again.run is s.run
    assert pickle.loads(pickle.dumps(s)) == s  # handed to worker processes
    assert TrainSettings.from_configs(s) is s


def test_missing_emissions_section_reads_the_environment_as_the_cli_does(monkeypatch):
    monkeypatch.setenv("COLMAN_EMISSIONS", "0")
    assert TrainSettings().emissions.emissions is False
    monkeypatch.setenv("COLMAN_EMISSIONS", "1")
    assert TrainSettings.from_configs({}).emissions.emissions is True


def test_a_section_the_command_lacks_or_of_the_wrong_class_is_a_programming_error():
    with pytest.raises(TypeError, match="TrainSettings has no section\\(s\\) eval"):
        TrainSettings.from_configs({"eval": EvalConfig()})
    with pytest.raises(TypeError, match="TrainSettings.train must be a A3CConfig, not DaggerConfig"):
        TrainSettings.from_configs({"train": DaggerConfig()})
