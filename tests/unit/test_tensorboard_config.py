"""TensorBoard gets the run's configuration beside its scalars: TOML in the Text tab, hyperparameters in HParams."""

from __future__ import annotations

import tomllib

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.hparams import plugin_data_pb2

from colman.cli.train import SECTIONS
from colman.config import build_configs
from colman.tracking.run import open_run


def _events(tb_dir):
    ea = EventAccumulator(str(tb_dir), size_guidance={"tensors": 0})
    ea.Reload()
    return ea


def test_a_run_writes_its_config_as_text_and_hparams(tmp_path):
    configs = build_configs(SECTIONS, None, {"run": {"runs_dir": str(tmp_path), "name": "r", "seed": 5},
                                             "model": {"head": "central"}, "emissions": {"emissions": False}})  # fmt: skip
    with open_run("train", configs) as run:
        run.log(1, {"train/success": 0.5})
    ea = _events(tmp_path / "r" / "tb")
    (text_event,) = ea.Tensors("config/text_summary")
    text = text_event.tensor_proto.string_val[0].decode()
    toml = "\n".join(line[4:] for line in text.splitlines())
    assert tomllib.loads(toml)["model"]["head"] == "central"
    content = ea.PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    hp = start.session_start_info.hparams
    assert hp["model.head"].string_value == "central" and hp["run.seed"].number_value == 5
    assert hp["model.text"].bool_value is False
    experiment = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    assert "train/success" in [m.name.tag for m in experiment.metric_infos]
    assert [e.value for e in ea.Scalars("train/success")] == [0.5]


def test_a_resumed_run_does_not_write_them_twice(tmp_path):
    configs = build_configs(SECTIONS, None, {"run": {"runs_dir": str(tmp_path), "name": "r"},
                                             "emissions": {"emissions": False}})  # fmt: skip
    with open_run("train", configs) as run:
        run.log(1, {"train/success": 0.5})
    with open_run("train", configs, resume=True) as run:
        run.log(2, {"train/success": 0.7})
    ea = _events(tmp_path / "r" / "tb")
    assert len(ea.Tensors("config/text_summary")) == 1
