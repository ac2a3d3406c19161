"""colman train: bad model settings, an empty --resume and unknown --val-scenes stop with one line before any run
directory exists (they used to leave runs/CLIP-D-.../ behind, start a new run, or fail after training began)."""

from __future__ import annotations

import pytest
import torch

from colman.cli.app import main


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--encoder", "clip", "--clip-checkpoint", "{tmp}/nope.pt"], "does not exist"),
        (["--encoder", "clip", "--clip-checkpoint", "{tmp}/fake.pt"], "not a colman finetune-clip checkpoint"),
        (["--encoder", "clip", "--clip-model", "NoSuchModel"], "unknown open_clip model"),
        (["--resume", ""], "--resume needs the name"),
        (["--val-scenes", "nosuch"], "--val-scenes"),
    ],
)
def test_bad_settings_write_no_run(tmp_path, capsys, extra, words):
    torch.save({"weights": torch.zeros(2)}, tmp_path / "fake.pt")
    runs = tmp_path / "runs"
    args = ["train", "--runs-dir", str(runs), "--episodes", "1", "--no-emissions", "--no-progress", "--serial"]
    assert main([*args, *(a.replace("{tmp}", str(tmp_path)) for a in extra)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1 and words in err, err
    assert not runs.exists()
