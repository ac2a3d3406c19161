"""Configs: defaults, files, CLI overrides, and bad values caught when the config is built."""

from __future__ import annotations

import json

import pytest

from colman.config import A3CConfig, ModelConfig, SimConfig, TaskConfig, build_configs, dump_toml, load_config_file
from colman.config.core import option
from colman.errors import ConfigError


def test_defaults_follow_the_reference_code():
    sim, task, a3c = SimConfig(), TaskConfig(), A3CConfig()
    assert sim.grid_size == 0.25 and sim.visibility_distance == 1.25 and sim.fov == 90.0 and sim.horizon == 0.0
    assert task.max_agent_steps == 500 and task.min_pickup_distance == 8 and task.action_set == "code"
    assert a3c.rollout == 50 and a3c.gamma == 0.99 and a3c.lr == 1e-4 and a3c.grad_clip == 3.0
    assert a3c.trainer == "hogwild" and a3c.algo == "a3c"


def test_each_trainer_has_its_own_default_update():
    """--rollout, --algo and --ppo-minibatches left to the trainer: the reference's A3C over 50-step rollouts for
    hogwild and --distributed, the PPO recipe for --trainer batched; what was derived is not taken as given."""
    batched = A3CConfig(trainer="batched")
    assert (batched.rollout, batched.algo, batched.ppo_epochs, batched.ppo_minibatches, batched.envs) == (
        10, "ppo", 2, 4, 8)  # fmt: skip
    assert batched.derived_fields() == {"rollout", "algo", "ppo_minibatches"}
    assert A3CConfig(trainer="batched", envs=2).ppo_minibatches == 2  # at most --envs
    distributed = A3CConfig(trainer="batched", distributed=True)
    assert (distributed.rollout, distributed.algo) == (50, "a3c")
    assert distributed.derived_fields() == {"rollout", "algo"}
    chosen = A3CConfig(trainer="batched", algo="a3c", rollout=20)
    assert (chosen.rollout, chosen.algo, chosen.ppo_minibatches) == (20, "a3c", 0) and not chosen.derived_fields()
    # a recorded config is what ran: built again from it, the values are the same and now given
    again = A3CConfig.from_dict(batched.to_dict())
    assert again == batched and not again.derived_fields()


def test_every_field_is_documented():
    import dataclasses

    from colman import config as cfgmod
    from colman.config.core import ConfigBase

    classes = [getattr(cfgmod, n) for n in cfgmod.__all__ if n.endswith("Config") and n != "ConfigBase"]
    assert len(classes) >= 11
    sections = [c.section for c in classes]
    assert len(set(sections)) == len(sections), "two configs share a section name"
    for cls in classes:
        assert issubclass(cls, ConfigBase)
        for f in dataclasses.fields(cls):
            assert f.metadata.get("help"), f"{cls.__name__}.{f.name} has no help text"


def test_make_env_is_a_one_liner():
    import colman

    env = colman.make_env(scenes="FloorPlan221", size=32, seed=0)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(env.agents) and obs[env.agents[0]]["rgb"].shape == (32, 32, 3)


def test_file_then_overrides(tmp_path):
    p = tmp_path / "exp.toml"
    p.write_text('[sim]\nsize = 64\nfov = 60.0\n[model]\nencoder = "clip"\ntext = true\n')
    cfgs = build_configs([SimConfig, ModelConfig], load_config_file(p), {"sim": {"size": 96}})
    assert cfgs["sim"].size == 96  # CLI beats file
    assert cfgs["sim"].fov == 60.0  # file beats default
    assert cfgs["model"].encoder == "clip" and cfgs["model"].text is True
    assert cfgs["sim"].grid_size == 0.25  # default kept


def test_json_config_file(tmp_path):
    p = tmp_path / "exp.json"
    p.write_text(json.dumps({"task": {"scene_type": "static"}}))
    assert build_configs([TaskConfig], load_config_file(p))["task"].scene_type == "static"


def test_toml_round_trip(tmp_path):
    cfgs = build_configs([SimConfig, TaskConfig], None, {"sim": {"size": 224}, "task": {"scenes": "FloorPlan201"}})
    p = tmp_path / "round.toml"
    p.write_text(dump_toml(cfgs))
    again = build_configs([SimConfig, TaskConfig], load_config_file(p))
    assert again == cfgs


@pytest.mark.parametrize(
    "section, values, fragment",
    [
        ("sim", {"size": "big"}, "must be a whole number"),
        ("sim", {"size": 8}, "below its minimum 16"),
        ("sim", {"agents": 9}, "above its maximum 4"),
        ("sim", {"backend": "unity"}, "is not one of embedded, ai2thor"),
        ("sim", {"fov": True}, "must be a number"),
        ("model", {"text": "yes"}, "must be true or false"),
        ("model", {"text": True}, "needs the CLIP encoder"),
        ("sim", {"colour": 1}, "unknown config key [sim] colour"),
    ],
)
def test_bad_values_are_rejected_at_build_time(section, values, fragment):
    classes = {"sim": SimConfig, "model": ModelConfig}
    with pytest.raises(ConfigError) as e:
        build_configs([classes[section]], None, {section: values})
    assert fragment in str(e.value)
    assert "\n" not in str(e.value)


def test_unknown_table_and_bad_file(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[simulator]\nsize = 3\n")
    with pytest.raises(ConfigError, match=r"\[simulator\] that this command does not use"):
        build_configs([SimConfig], load_config_file(p))
    p.write_text("[sim\nsize=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config_file(p)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config_file(tmp_path / "missing.toml")
    p.write_text("size = 3\n")
    with pytest.raises(ConfigError, match="must be a table"):
        load_config_file(p)


def test_list_fields_and_replace():
    import dataclasses

    from colman.config.core import ConfigBase

    @dataclasses.dataclass(frozen=True)
    class Demo(ConfigBase):
        section = "demo"
        modules: list[str] = option([], "Modules.")
        gpus: list[int] = option([1], "GPUs.", min=0)

    d = Demo.from_dict({"modules": "a, b"})
    assert d.modules == ["a", "b"] and d.gpus == [1]
    assert Demo().modules == [] and Demo().modules is not Demo().modules
    with pytest.raises(ConfigError, match="below its minimum"):
        Demo(gpus=[2, -1])
    assert d.replace(gpus=[3]).gpus == [3] and d.gpus == [1]


def test_paper_experiment_configs_load_and_name_their_experiment():
    from pathlib import Path

    from colman.cli.train import SECTIONS
    from colman.tracking.emissions_report import experiment_name

    folder = Path(__file__).resolve().parents[2] / "configs" / "paper"
    files = sorted(folder.glob("*.toml"))
    assert [f.stem for f in files] == sorted(["CNN-S", "CNN-D", "CLIP-S-WOT", "CLIP-D-WOT", "CLIP-D-WT"])
    for f in files:
        cfgs = build_configs(SECTIONS, load_config_file(f))
        as_dicts = {k: v.to_dict() for k, v in cfgs.items()}
        assert experiment_name(as_dicts) == f.stem


@pytest.mark.parametrize(
    "name, content, fragment",
    [
        ("list.json", b"[1, 2]", "must hold tables"),
        ("scalar.json", b"3", "must hold tables"),
        ("binary.toml", b"\xff\xfe\x00garbage\x80", "is not UTF-8 text"),
        ("latin1.json", '{"sim": {"size": "\xe9"}}'.encode("latin-1"), "is not UTF-8 text"),
    ],
)
def test_config_file_of_the_wrong_kind_is_a_config_error(tmp_path, name, content, fragment):
    """A JSON list/scalar or a binary file given to --config: one ConfigError line, not an internal error."""
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(ConfigError) as e:
        load_config_file(p)
    assert fragment in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


def test_config_file_that_is_a_folder_says_so(tmp_path):
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        load_config_file(tmp_path)


@pytest.mark.parametrize("field", ["fov", "grid_size"])
def test_nan_is_refused_for_numbers(field):
    """NaN passes every < / > bound check; it must be refused, or it reaches the simulator or CodeCarbon."""
    with pytest.raises(ConfigError, match="not a number"):
        SimConfig(**{field: float("nan")})
