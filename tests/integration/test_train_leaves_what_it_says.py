"""What a stopped or refused ``colman train`` leaves: an interrupt names the run to resume, a start refused after
the run directory was made leaves no run behind, and a study's runs are not in git's way."""

from __future__ import annotations

import subprocess
from pathlib import Path

import torch

from colman.cli.app import main
from colman.rl import session

ROOT = Path(__file__).resolve().parents[2]


def _toy(tmp_path) -> list[str]:
    cfg = tmp_path / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\n')
    return ["train", "--config", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--episodes", "4", "--val-every",
            "0", "--no-emissions", "--no-progress"]  # fmt: skip


def test_an_interrupt_names_the_run_to_resume(tmp_path, capsys, monkeypatch):
    def stopped(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(session.Trainer, "train", stopped)
    capsys.readouterr()
    assert main([*_toy(tmp_path), "--serial"]) == 130
    (run,) = [p.name for p in (tmp_path / "runs").iterdir()]  # a generated name: the interrupt must say it
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("interrupted:") and f"colman train --resume {run}" in last and "RUN" not in last


def test_a_start_refused_after_the_run_directory_was_made_leaves_no_run(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # a machine without CUDA
    runs = tmp_path / "runs"
    for name in (["--name", "gpu"], []):  # named, and a generated name
        capsys.readouterr()
        assert main([*_toy(tmp_path), "--trainer", "batched", "--device", "cuda", *name]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--device cuda" in err[0]
        assert not runs.exists() or list(runs.iterdir()) == []
    (runs / "mine").mkdir(parents=True)  # an empty folder the user made and named: emptied, not removed
    assert main([*_toy(tmp_path), "--trainer", "batched", "--device", "cuda", "--name", "mine"]) == 2
    assert [p.name for p in runs.iterdir()] == ["mine"] and list((runs / "mine").iterdir()) == []


def test_a_studys_folder_is_ignored_by_git():
    for path in ("studies/heads/configs/sync.json", "studies/heads/report.md", "studies/heads/runs/sync/git.txt"):
        r = subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT, check=False)
        assert r.returncode == 0, path  # ignored: a study's own files do not make its runs' git.txt say "dirty"
