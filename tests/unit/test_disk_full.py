"""A full disk is the user's: one line naming the folder and the bytes needed; the previous file still loads.

The tests write to a small tmpfs (``mount -t tmpfs -o size=2m``: they run as root here; skipped where mounting is
not permitted).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess

import pytest
import torch

from colman.errors import DiskFullError
from colman.rl.checkpoint import load_checkpoint, save_checkpoint
from colman.tracking.atomic import atomic_open
from colman.tracking.logger import MetricLogger, read_metrics


@pytest.fixture
def small_fs(tmp_path):
    d = tmp_path / "small"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or 'mount failed'}): the test needs root")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


def _fill(d, leave: int) -> None:
    """Fill the filesystem of ``d`` up to ``leave`` free bytes."""
    free = shutil.disk_usage(d).free
    with open(d / "filler", "wb") as fh:
        with contextlib.suppress(OSError):
            fh.write(b"\0" * max(free - leave, 0))


def _temps(d):
    return [p for p in d.rglob(".*.tmp")]


def test_a_checkpoint_on_a_full_disk_fails_cleanly_and_the_previous_one_loads(small_fs):
    from colman.config import A3CConfig

    model = torch.nn.Linear(64, 256)  # 66 KB of weights
    ckdir = small_fs / "run" / "checkpoints"
    first = {"episodes": 10, "agent_steps": 100, "updates": 10}
    kw = {"optimizer": None, "configs": {"train": A3CConfig()}, "problem": "toy"}
    save_checkpoint([ckdir / "last.pt"], model=model, counters=first, **kw)
    size = (ckdir / "last.pt").stat().st_size
    _fill(small_fs, size // 2)
    with torch.no_grad():
        model.weight.add_(1.0)
    with pytest.raises(DiskFullError) as e:
        save_checkpoint([ckdir / "last.pt"], model=model, counters={**first, "episodes": 20}, **kw)
    msg = str(e.value)
    assert msg.startswith(f"no space left in {ckdir} (") and "writing last.pt needed " in msg and "\n" not in msg
    assert load_checkpoint(ckdir / "last.pt")["counters"]["episodes"] == 10  # the previous one, intact
    assert _temps(small_fs) == []


def test_a_streamed_write_and_a_metrics_row_on_a_full_disk(small_fs):
    with pytest.raises(DiskFullError, match=r"no space left in .*shards \(.*big\.bin needed more than .*MiB"):
        with atomic_open(small_fs / "shards" / "big.bin") as fh:  # as a shard's images are written
            for _ in range(4):
                fh.write(os.urandom(2**20))
    assert _temps(small_fs) == [] and not (small_fs / "shards" / "big.bin").exists()
    log = MetricLogger(small_fs, tensorboard=False)
    log.log(1, {"train/success": 1.0})
    before = (small_fs / "metrics.jsonl").read_bytes()
    _fill(small_fs, 0)
    with pytest.raises(DiskFullError, match=r"writing metrics\.jsonl needed 8\.. KiB"):
        log.log(2, {"train/success": 0.5}, note="x" * 8192)
    log.close()
    assert (small_fs / "metrics.jsonl").read_bytes() == before  # no torn row
    assert [r["step"] for r in read_metrics(small_fs)] == [1]


def test_train_on_a_full_disk_exits_with_one_line(small_fs, tmp_path, capsys):
    from colman.cli.app import main

    toy = tmp_path / "toy.toml"
    toy.write_text('[train]\nproblem = "toy"\n')
    args = ["train", "--config", str(toy), "--runs-dir", str(small_fs / "runs"), "--name", "t", "--serial",
            "--no-emissions", "--no-progress", "--checkpoint-every", "2", "--log-every", "1"]  # fmt: skip
    assert main([*args, "--episodes", "2"]) == 0
    last = small_fs / "runs" / "t" / "checkpoints" / "last.pt"
    good = last.read_bytes()
    assert len(good) > 64 * 1024
    _fill(small_fs, len(good) // 2)  # room for the log rows, not for a checkpoint
    capsys.readouterr()
    resume = [a for a in args if a not in ("--name", "t")]
    code = main([*resume, "--resume", "t", "--episodes", "4"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith(f"error: no space left in {last.parent} ("), err
    assert "internal error" not in " ".join(err)
    assert last.read_bytes() == good and load_checkpoint(last)["counters"]["episodes"] == 2
    assert _temps(small_fs) == []
