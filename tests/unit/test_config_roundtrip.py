"""Configs round-trip: --print-config is a valid --config, a run's config.json reruns it, near misses get hints."""

from __future__ import annotations

import json
import tomllib

import pytest

from colman.cli.app import main
from colman.config import build_configs, dump_toml, load_config_file
from colman.errors import ConfigError, did_you_mean
from colman.scenes import resolve_scenes


def _sections(command: str):
    import importlib

    module = {"finetune-clip": "finetune", "eval": "evaluate"}.get(command, command)
    return importlib.import_module(f"colman.cli.{module}").SECTIONS


@pytest.mark.parametrize("command", ["train", "eval", "collect", "finetune-clip"])
def test_dumped_toml_builds_the_same_configs(command, tmp_path):
    sections = _sections(command)
    overrides = {"run": {"seed": 7, "name": "x y"}, "sim": {"size": 64}}
    configs = build_configs(sections, None, {s: v for s, v in overrides.items() if s in {c.section for c in sections}})
    text = dump_toml(configs, header="a header")
    again = build_configs(sections, tomllib.loads(text))
    assert {s: c.to_dict() for s, c in again.items()} == {s: c.to_dict() for s, c in configs.items()}


def test_print_config_is_a_valid_config_and_runs_nothing(tmp_path, capsys):
    runs = tmp_path / "runs"
    assert main(["train", "--head", "central", "--lr", "0.002", "--runs-dir", str(runs), "--print-config"]) == 0
    text = capsys.readouterr().out
    data = tomllib.loads(text)
    assert data["model"]["head"] == "central" and data["train"]["lr"] == 0.002
    assert not runs.exists()  # nothing ran
    f = tmp_path / "c.toml"
    f.write_text(text)
    assert main(["train", "--config", str(f), "--print-config"]) == 0
    assert capsys.readouterr().out == text


def test_a_runs_own_config_json_is_a_valid_config(tmp_path, capsys):
    from colman.cli.train import SECTIONS
    from colman.tracking.run import open_run

    configs = build_configs(
        SECTIONS, None, {"run": {"name": "old", "runs_dir": str(tmp_path)}, "model": {"head": "central"}}
    )
    with open_run("train", configs, tensorboard=False):
        pass
    path = tmp_path / "old" / "config.json"
    assert json.loads(path.read_text())["kind"] == "train"
    tables = load_config_file(path)
    assert "name" not in tables["run"]  # a new run gets a new name (the old one would be refused)
    assert main(["train", "--config", str(path), "--print-config"]) == 0
    out = tomllib.loads(capsys.readouterr().out)
    assert out["model"]["head"] == "central" and out["run"]["runs_dir"] == str(tmp_path)


def test_near_misses_get_did_you_mean(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[task]\nscene_typ = "static"\n')
    from colman.cli.train import SECTIONS

    with pytest.raises(ConfigError, match=r"scene_typ \(did you mean scene_type"):
        build_configs(SECTIONS, load_config_file(f))
    with pytest.raises(ConfigError, match=r"\[modle\] \(did you mean model\?\)"):
        build_configs(SECTIONS, {"modle": {}})
    with pytest.raises(ConfigError, match=r"'synk' is not one of .*\(did you mean sync\?\)"):
        build_configs(SECTIONS, None, {"model": {"head": "synk"}})
    with pytest.raises(ConfigError, match=r"'living-tran' \(did you mean living-train"):
        resolve_scenes("living-tran")
    with pytest.raises(ConfigError, match=r"'floorplan2222' \(did you mean FloorPlan222"):
        resolve_scenes("floorplan2222")
    assert did_you_mean("zzz", ["sync", "central"]) == ""
