"""Checkpoints record the policy architecture; one written before the reference-faithful models is refused.

The same ModelConfig builds a different network since architecture 2 (belief ReLU, initialisation, central state,
marginal width 65): an old file must fail with one line, never load its weights silently into the new network.
"""

from __future__ import annotations

import pytest
import torch

from colman.cli.app import main
from colman.config import A3CConfig, ModelConfig, RunConfig
from colman.errors import CheckpointError
from colman.policies import build_model, load_model_checkpoint, save_model_checkpoint
from colman.policies.checkpoint import ARCHITECTURE
from colman.rl.checkpoint import load_checkpoint, save_checkpoint
from colman.rl.problems.toy import ToySyncModel

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def _rewrite(path, where=None, **changes) -> None:
    raw = torch.load(path, weights_only=True)
    part = raw if where is None else raw[where]
    for k, v in changes.items():
        if v is None:
            part.pop(k, None)
        else:
            part[k] = v
    torch.save(raw, path)


def test_policy_checkpoint_records_the_architecture_and_refuses_older_ones(tmp_path) -> None:
    model = build_model(ModelConfig(head="sync", cnn_channels=8))
    path = save_model_checkpoint(tmp_path / "m.pt", model)
    assert torch.load(path, weights_only=True)["architecture"] == ARCHITECTURE == 2
    load_model_checkpoint(path)  # the current architecture loads
    _rewrite(path, architecture=None)  # what colman 0.1.0 wrote: no architecture key
    with pytest.raises(CheckpointError) as err:
        load_model_checkpoint(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg
    assert "written by colman before" in msg and "retrain or use colman 0.1.0" in msg
    _rewrite(path, architecture=ARCHITECTURE + 1)
    with pytest.raises(CheckpointError, match="newer colman"):
        load_model_checkpoint(path)


def _train_checkpoint(tmp_path):
    model = ToySyncModel()
    return save_checkpoint(tmp_path / "last.pt", model=model, optimizer=None, counters={"episodes": 1},
                           configs={"train": A3CConfig(episodes=1), "run": RunConfig()}, problem="toy")  # fmt: skip


def test_training_checkpoint_records_the_architecture_and_refuses_older_ones(tmp_path) -> None:
    path = _train_checkpoint(tmp_path)
    assert load_checkpoint(path)["policy"]["architecture"] == ARCHITECTURE
    _rewrite(path, "policy", architecture=None)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    assert "\n" not in str(err.value) and "retrain or use colman 0.1.0" in str(err.value)
    _rewrite(path, "policy", architecture=1)
    with pytest.raises(CheckpointError, match="architecture 1, this colman builds 2"):
        load_checkpoint(path)


def test_eval_of_an_old_checkpoint_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    path = _train_checkpoint(tmp_path)
    _rewrite(path, "policy", architecture=None)
    code = main(["eval", "--no-emissions", "--runs-dir", str(tmp_path / "runs"), "--agent", "checkpoint",
                 "--checkpoint", str(path)])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "written by colman before" in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())  # nothing created
