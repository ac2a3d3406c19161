"""Checkpoint files: last.pt is a hard link to the newest ep*.pt (not a second copy); evaluation-only exports
drop the optimiser and RNG states."""

from __future__ import annotations

import os

import pytest
import torch
from torch import nn

import colman.rl.checkpoint as ckpt
from colman.errors import CheckpointError
from colman.rl.checkpoint import export_eval_checkpoint, load_checkpoint, save_checkpoint, set_rng_states


def _save(paths, model, opt, episodes):
    return save_checkpoint(paths, model=model, optimizer=opt, counters={"episodes": episodes}, configs={},
                           problem="toy")  # fmt: skip


@pytest.fixture
def trained():
    model = nn.Linear(64, 64)
    opt = torch.optim.Adam(model.parameters())
    model(torch.randn(2, 64)).sum().backward()
    opt.step()
    return model, opt


def test_last_is_a_hard_link_to_the_newest_checkpoint(tmp_path, trained):
    model, opt = trained
    ep1, ep2, last = tmp_path / "ep1.pt", tmp_path / "ep2.pt", tmp_path / "last.pt"
    _save([ep1, last], model, opt, 1)
    assert os.stat(ep1).st_ino == os.stat(last).st_ino
    before = ep1.read_bytes()
    _save([ep2, last], model, opt, 2)
    assert os.stat(ep2).st_ino == os.stat(last).st_ino != os.stat(ep1).st_ino
    assert ep1.read_bytes() == before and load_checkpoint(ep1)["counters"]["episodes"] == 1  # the old one kept
    assert load_checkpoint(last)["counters"]["episodes"] == 2
    assert not list(tmp_path.glob(".*.tmp"))


def test_without_hard_links_last_is_an_atomic_copy(tmp_path, trained, monkeypatch):
    def no_links(src, dst):
        raise OSError(1, "Operation not permitted")

    monkeypatch.setattr(ckpt.os, "link", no_links)
    model, opt = trained
    ep, last = tmp_path / "ep1.pt", tmp_path / "last.pt"
    _save([ep, last], model, opt, 1)
    assert os.stat(ep).st_ino != os.stat(last).st_ino and ep.read_bytes() == last.read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))


def test_an_evaluation_only_export_drops_the_optimiser(tmp_path, trained):
    model, opt = trained
    full = _save([tmp_path / "ep1.pt"], model, opt, 1)
    out = export_eval_checkpoint(full, tmp_path / "policy.pt")
    ck = load_checkpoint(out)
    assert ck["optimizer"] is None and ck["rng"] is None and ck["eval_only"] is True
    assert all(torch.equal(ck["policy"]["state_dict"][k], v) for k, v in model.state_dict().items())
    assert out.stat().st_size < 0.5 * full.stat().st_size  # Adam keeps two moments per weight
    with pytest.raises(CheckpointError, match="evaluation-only export"):
        set_rng_states(ck["rng"])
