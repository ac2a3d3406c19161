"""colman study end to end on a tiny config: spec -> runs -> evaluations -> report, killed half-way and resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from colman.cli.app import main
from colman.study.runner import final_checkpoint

BUDGET = 6

SPEC = f"""
[study]
title = "tiny heads"
about = "Two tiny runs for the test."
episodes = {BUDGET}
common = "common.toml"

[eval]
splits = ["val", "test"]
episodes = 2
scenes = {{ val = "FloorPlan221", test = "FloorPlan226" }}
baselines = ["random"]

[[run]]
name = "sync"
config = "sync.toml"
paper = "CNN-D"

[[run]]
name = "marginal"
config = "marginal.toml"
"""

COMMON = """
[task]
scenes = "FloorPlan201"
scene_type = "static"
max_agent_steps = 24

[train]
serial = true
checkpoint_every = 1
log_every = 1
val_every = 0

[emissions]
emissions = false
"""


def _study(tmp_path: Path) -> Path:
    d = tmp_path / "tiny"
    d.mkdir()
    (d / "study.toml").write_text(SPEC)
    (d / "common.toml").write_text(COMMON)
    (d / "sync.toml").write_text('[model]\nhead = "sync"\n')
    (d / "marginal.toml").write_text('[model]\nhead = "marginal"\n')
    return d


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in sorted(folder.iterdir())}


def test_study_killed_in_its_second_run_resumes_and_reports(tmp_path, capsys):
    spec, out = _study(tmp_path), tmp_path / "out"
    cmd = [sys.executable, "-m", "colman.cli.app", "study", "run", str(spec), "--out", str(out), "--in-process"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    second = out / "runs" / "marginal" / "checkpoints" / "ep0000001.pt"
    try:
        deadline = time.monotonic() + 600
        while not second.is_file():  # the first run is trained and scored, the second has begun
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the study never reached its second run"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # kill -9: no clean-up of any kind
        proc.wait()
    stopped_at, _ = final_checkpoint(out, "marginal")
    assert 1 <= stopped_at < BUDGET  # killed in the middle of the second run
    sync_ckpts = _files(out / "runs" / "sync" / "checkpoints")
    assert (out / "runs" / f"sync-val-ep{BUDGET}" / "results.json").is_file()

    capsys.readouterr()
    assert main(["study", "status", str(spec), "--out", str(out)]) == 0
    status = capsys.readouterr().out
    assert "done     train  sync" in status and "partial  train  marginal" in status
    assert f"{stopped_at} of {BUDGET} episodes" in status

    assert main(["study", "run", str(spec), "--out", str(out), "--in-process"]) == 0
    assert _files(out / "runs" / "sync" / "checkpoints") == sync_ckpts  # the finished run is not retrained
    assert not (out / "runs" / "sync" / "resumes.jsonl").exists()
    resumes = (out / "runs" / "marginal" / "resumes.jsonl").read_text().splitlines()
    assert len(resumes) == 1  # the stopped run continued through colman train --resume
    assert final_checkpoint(out, "marginal")[0] == BUDGET
    steps = [r["step"] for r in map(json.loads, (out / "runs" / "marginal" / "metrics.jsonl").read_text().splitlines())
             if "train/success" in r]  # fmt: skip
    assert steps == list(range(1, BUDGET + 1))  # every episode logged once across the kill

    report = json.loads((out / "report.json").read_text())
    assert report["complete"] and report["missing"] == []
    assert [r["name"] for r in report["runs"]] == ["sync", "marginal"]
    for r in report["runs"]:
        assert r["episodes"] == BUDGET and r["train"]["source"] == f"train @ {BUDGET} ep"
        for split in ("val", "test"):
            assert r["eval"][split]["episodes"] == 2 and r["eval"][split]["success"]["ci"] is not None
    assert report["baselines"][0]["eval"]["val"]["episodes"] == 2
    comps = report["comparisons"]
    assert [(c["a"], c["b"], c["split"], c["paired_episodes"]) for c in comps] == [
        ("sync", "marginal", "val", 2), ("sync", "marginal", "test", 2)]  # fmt: skip
    assert all(0.0 <= c["success"]["mcnemar"]["p"] <= 1.0 and "significant" in c["statement"] for c in comps)
    md = (out / "report.md").read_text()
    assert "Table II-style" in md and "0.3603" in md  # the paper's CNN-D validation success beside the runs
    assert "Which differences are significant" in md and "random agent (reference)" in md
    for fig in ("fig5", "fig6", "fig7"):
        assert (out / "figures" / f"{fig}.png").read_bytes()[:4] == b"\x89PNG" and f"figures/{fig}.png" in md

    before = (out / "commands.jsonl").read_text()
    assert main(["study", "run", str(spec), "--out", str(out), "--in-process"]) == 0
    assert (out / "commands.jsonl").read_text() == before  # nothing left to do: nothing runs


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda d: (d / "study.toml").unlink(), "no study spec"),
        (lambda d: (d / "study.toml").write_text(SPEC + "\n[extra]\n"), "unknown key"),
        (lambda d: (d / "study.toml").write_text(SPEC.replace('"marginal.toml"', '"missing.toml"')), "missing.toml"),
        (lambda d: (d / "study.toml").write_text(SPEC.replace('title = "tiny heads"', 'trainer = "nope"')), "trainer"),
        (lambda d: (d / "study.toml").write_text(SPEC.replace("episodes = 6", "episodes = 0")), "positive integer"),
        (lambda d: (d / "common.toml").write_text(COMMON.replace("[train]", "[train]\nepisodes = 5")), "budget"),
        (lambda d: (d / "sync.toml").write_text('[model]\nhead = "nope"\n'), "head"),
        (lambda d: (d / "sync.toml").write_text('[model]\nheads = "sync"\n'), "heads"),
    ],
)
def test_bad_study_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, edit, words):
    spec, out = _study(tmp_path), tmp_path / "out"
    edit(spec)
    capsys.readouterr()
    assert main(["study", "run", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and words in err[0]
    assert not out.exists()


def test_study_steps_make_the_clip_its_runs_train_with(tmp_path):
    """collect + finetune-clip as study steps; the CLIP run gets the step's checkpoint; the report says what it is."""
    d = tmp_path / "enc"
    d.mkdir()
    (d / "study.toml").write_text(
        '[study]\nepisodes = 1\ncommon = "common.toml"\n[eval]\nsplits = ["val"]\nepisodes = 1\n'
        'scenes = { val = "FloorPlan221" }\n'
        '[[step]]\nname = "frames"\ncommand = "collect"\nconfig = "collect.toml"\n'
        '[[step]]\nname = "finetune"\ncommand = "finetune-clip"\nconfig = "finetune.toml"\nargs = ["--data", "{frames}"]\n'
        '[[run]]\nname = "clip-text"\nconfig = "clip.toml"\npaper = "CLIP-D-WT"\n'
        'args = ["--clip-checkpoint", "{finetune}"]\n'
    )
    (d / "common.toml").write_text(COMMON)
    (d / "clip.toml").write_text('[model]\nencoder = "clip"\ntext = true\n')
    (d / "collect.toml").write_text(
        '[collect]\nscenes = "FloorPlan201,FloorPlan202,FloorPlan203"\npositions_per_scene = 2\nframe_size = 64\n'
        "serial = true\n[emissions]\nemissions = false\n"
    )
    (d / "finetune.toml").write_text(
        '[finetune]\nmodel = "colman-clip-tiny"\nfreeze = "none"\nepochs = 1\n[emissions]\nemissions = false\n'
    )
    out = tmp_path / "out"
    assert main(["study", "run", str(d), "--out", str(out), "--in-process"]) == 0
    clip = out / "runs" / "finetune" / "clip_best.pt"
    assert (out / "done" / "frames.json").is_file() and (out / "done" / "finetune.json").is_file()
    cfg = json.loads((out / "runs" / "clip-text" / "config.json").read_text())
    assert Path(cfg["configs"]["model"]["clip_checkpoint"]) == clip.resolve()
    report = json.loads((out / "report.json").read_text())
    assert report["complete"] and report["runs"][0]["experiment"] == "CLIP-S-WT"
    (note,) = report["clip_notes"]
    assert "random initialisation" in note and "not the paper's CLIP" in note
    import torch

    frames = torch.load(clip, map_location="cpu", weights_only=True)["data"]["frames"]
    assert f"on {sum(frames.values())} frames" in note
    before = (out / "commands.jsonl").read_text()
    assert main(["study", "run", str(d), "--out", str(out), "--in-process"]) == 0
    assert (out / "commands.jsonl").read_text() == before  # the steps are not run again
