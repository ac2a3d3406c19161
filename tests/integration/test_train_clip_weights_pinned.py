"""A CLIP policy's weights file: stored as an absolute path (eval from another folder finds it), and a file replaced
since training is refused by eval --checkpoint and --resume (the policy would read other features silently)."""

from __future__ import annotations

import json

import torch

from colman.cli.app import main

TINY = ["--serial", "--scenes", "FloorPlan201", "--scene-type", "static", "--max-agent-steps", "24", "--no-emissions",
        "--no-progress", "--checkpoint-every", "1", "--log-every", "1", "--val-every", "0"]  # fmt: skip


def _weights(path, seed: int, name: str) -> None:
    import open_clip

    torch.manual_seed(seed)
    torch.save(open_clip.create_model(name, pretrained=None).state_dict(), path)


def test_clip_weights_are_pinned_by_path_and_fingerprint(tmp_path, monkeypatch, capsys, tiny_clip):
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir()
    elsewhere.mkdir()
    _weights(work / "clip.pt", 0, tiny_clip)
    runs = str(tmp_path / "runs")
    monkeypatch.chdir(work)
    args = ["train", "--name", "c", "--runs-dir", runs, "--encoder", "clip", "--clip-model", tiny_clip,
            "--clip-pretrained", "clip.pt", *TINY]  # fmt: skip
    assert main([*args, "--episodes", "1"]) == 0
    stored = json.loads((tmp_path / "runs" / "c" / "config.json").read_text())["configs"]["model"]
    assert stored["clip_pretrained"] == str(work / "clip.pt")  # absolute, whatever the folder it was typed in
    monkeypatch.chdir(elsewhere)
    ck = str(tmp_path / "runs" / "c" / "checkpoints" / "last.pt")
    ev = ["eval", "--checkpoint", ck, "--split", "val", "--scenes", "FloorPlan221", "--episodes", "1",
          "--runs-dir", runs, "--no-emissions"]  # fmt: skip
    assert main([*ev, "--name", "e1"]) == 0
    _weights(work / "clip.pt", 1, tiny_clip)  # the file is replaced by other weights
    capsys.readouterr()
    assert main([*ev, "--name", "e2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "other CLIP weights" in err, err
    assert (
        main(["train", "--resume", "c", "--runs-dir", runs, "--episodes", "2", "--no-emissions", "--no-progress"]) == 2
    )
    assert "other CLIP weights" in capsys.readouterr().err
    assert not (tmp_path / "runs" / "c" / "resumes.jsonl").exists()  # refused before the run was reopened
