"""Messages that name the real problem: a letter O for a zero in a scene name, a policy checkpoint given as CLIP
weights, an open_clip model JSON given as a config, a text file given as a checkpoint. Each is one line, exit 2,
and writes no run."""

from __future__ import annotations

import json

import pytest

from colman.cli.app import main
from colman.config import A3CConfig, RunConfig
from colman.errors import ConfigError
from colman.rl.checkpoint import save_checkpoint
from colman.rl.problems.toy import ToySyncModel
from colman.scenes import resolve_scenes


def _error(capsys, args: list[str]) -> str:
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_a_letter_o_for_a_zero_suggests_the_scene_meant():
    with pytest.raises(ConfigError) as e:
        resolve_scenes("FloorPlan2O1")
    assert "did you mean FloorPlan201?" in str(e.value) and "FloorPlan221" not in str(e.value)
    with pytest.raises(ConfigError, match=r"did you mean FloorPlan210\?"):
        resolve_scenes("floorplan21o")


def test_eval_scenes_with_a_letter_o(tmp_path, capsys):
    err = _error(capsys, ["eval", "--scenes", "FloorPlan2O1", "--runs-dir", str(tmp_path / "runs")])
    assert "did you mean FloorPlan201?" in err and "FloorPlan221" not in err
    assert not (tmp_path / "runs").exists()


def _policy_checkpoint(tmp_path):
    folder = tmp_path / "runs" / "x" / "checkpoints"
    folder.mkdir(parents=True)
    return save_checkpoint(folder / "last.pt", model=ToySyncModel(), optimizer=None, counters={"episodes": 1},
                           configs={"train": A3CConfig(episodes=1), "run": RunConfig()}, problem="toy")  # fmt: skip


@pytest.mark.parametrize("option", ["--clip-checkpoint", "--clip-pretrained"])
def test_a_policy_checkpoint_given_as_clip_weights_says_what_it_is_and_what_is_wanted(tmp_path, capsys, option):
    ck = _policy_checkpoint(tmp_path)
    runs = tmp_path / "runs"
    err = _error(capsys, ["train", "--encoder", "clip", option, str(ck), "--episodes", "1", "--serial",
                          "--no-emissions", "--runs-dir", str(runs), "--name", "t"])  # fmt: skip
    assert "is a colman policy checkpoint" in err and "clip_best.pt" in err and "colman finetune-clip" in err
    assert option in err and "plain open_clip weights" not in err
    assert sorted(p.name for p in runs.iterdir()) == ["x"]  # no run was made


def test_an_open_clip_model_json_as_config_is_not_a_colman_config(tmp_path, capsys):
    cfg = tmp_path / "ViT-B-32.json"
    cfg.write_text(json.dumps({"embed_dim": 512, "vision_cfg": {"image_size": 224}, "text_cfg": {"width": 512}}))
    err = _error(capsys, ["train", "--config", str(cfg), "--runs-dir", str(tmp_path / "runs")])
    assert "is not a colman config" in err and "open_clip" in err and "must be a table" not in err
    assert "--print-config" in err
    assert not (tmp_path / "runs").exists()


def test_a_text_file_as_checkpoint_is_not_a_checkpoint(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# colman\n\nA toolkit.\n")
    err = _error(capsys, ["eval", "--checkpoint", str(readme), "--runs-dir", str(tmp_path / "runs")])
    assert "is not a checkpoint" in err and "damaged" not in err
    assert not (tmp_path / "runs").exists()
