"""--tracker wandb: the run's config and metrics also go to a wandb run in its offline mode (colman[wandb])."""

from __future__ import annotations

import pytest

from colman.cli.train import SECTIONS
from colman.config import build_configs
from colman.errors import ConfigError
from colman.tracking.run import open_run


def _configs(tmp_path, tracker: str):
    return build_configs(SECTIONS, None, {"run": {"runs_dir": str(tmp_path), "name": "r", "tracker": tracker},
                                          "model": {"head": "central"}, "emissions": {"emissions": False}})  # fmt: skip


def test_offline_wandb_gets_the_config_and_the_metrics(tmp_path, monkeypatch):
    pytest.importorskip("wandb")  # the colman[wandb] extra
    monkeypatch.delenv("WANDB_MODE", raising=False)  # offline is colman's default: no account, no network
    with open_run("train", _configs(tmp_path, "wandb"), tensorboard=False) as run:
        run.log(1, {"train/success": 0.25})
        run.log(2, {"train/success": 0.75})
    (offline,) = (tmp_path / "r" / "wandb").glob("offline-run-*")
    (records,) = offline.glob("run-*.wandb")
    data = records.read_bytes()  # wandb's own record file: the keys and values are in it as JSON text
    assert b"train/success" in data and b"0.75" in data
    assert b"model.head" in data and b"central" in data
    assert (tmp_path / "r" / "metrics.jsonl").read_text().count("train/success") == 2  # still the run's record


def test_no_tracker_by_default_and_a_clear_error_without_the_package(tmp_path, monkeypatch):
    with open_run("train", _configs(tmp_path, "none"), tensorboard=False) as run:
        run.log(1, {"train/success": 0.5})
    assert not (tmp_path / "r" / "wandb").exists()
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a))
    with pytest.raises(ConfigError, match=r"pip install .*colman\[wandb\]"):
        _configs(tmp_path, "wandb")  # refused when the options are read, before any run directory
