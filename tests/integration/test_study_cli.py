"""colman study end to end on a tiny config: spec -> runs -> evaluations (scene splits x seen / unseen target
classes) -> report, killed half-way and resumed."""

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
from study_folder import write_study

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
targets = ["seen", "unseen"]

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
scene_type = "dynamic"
target_split = "seen"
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
    return write_study(
        tmp_path,
        "tiny",
        {
            "study.toml": SPEC,
            "common.toml": COMMON,
            "sync.toml": '[model]\nhead = "sync"\ngoal_embedding = "learned"\n',
            "marginal.toml": '[model]\nhead = "marginal"\n',
        },
    )


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in sorted(folder.iterdir())}


SLOTS = ("val-seen", "val-unseen", "test-seen", "test-unseen")


def _episodes(run_dir: Path) -> list[tuple[str, int, str]]:
    rows = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    return sorted((r["scene"], r["index"], r["target"]) for r in rows)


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
    for slot in SLOTS:  # the first run was scored on every scene split x target-class split
        assert (out / "runs" / f"sync-{slot}-ep{BUDGET}" / "results.json").is_file()
    cfg = json.loads((out / "configs" / f"sync-val-unseen-ep{BUDGET}.json").read_text())
    assert cfg["task"]["target_split"] == "unseen" and "target" not in cfg["task"]  # colman eval --target-split
    unfinished = out / "runs" / f"sync-test-unseen-ep{BUDGET}"
    scored_before = _episodes(unfinished)
    (unfinished / "results.json").unlink()  # as if killed while scoring it

    capsys.readouterr()
    assert main(["study", "status", str(spec), "--out", str(out)]) == 0
    status = capsys.readouterr().out
    assert "done     train  sync" in status and "partial  train  marginal" in status
    assert f"{stopped_at} of {BUDGET} episodes" in status
    assert f"done     eval   sync-val-unseen-ep{BUDGET}" in status
    assert f"todo     eval   sync-test-unseen-ep{BUDGET}" in status and "test, unseen classes" in status

    assert main(["study", "run", str(spec), "--out", str(out), "--in-process"]) == 0
    assert _files(out / "runs" / "sync" / "checkpoints") == sync_ckpts  # the finished run is not retrained
    assert not (out / "runs" / "sync" / "resumes.jsonl").exists()
    resumes = (out / "runs" / "marginal" / "resumes.jsonl").read_text().splitlines()
    assert len(resumes) == 1  # the stopped run continued through colman train --resume
    assert final_checkpoint(out, "marginal")[0] == BUDGET
    steps = [r["step"] for r in map(json.loads, (out / "runs" / "marginal" / "metrics.jsonl").read_text().splitlines())
             if "train/success" in r]  # fmt: skip
    assert steps == list(range(1, BUDGET + 1))  # every episode logged once across the kill
    assert (unfinished.with_name(unfinished.name + ".interrupted-1") / "episodes.jsonl").is_file()  # kept aside
    assert _episodes(unfinished) == scored_before  # scored again, on the same fixed episodes

    from colman.classes import SEEN_TARGETS, UNSEEN_TARGETS

    for slot in SLOTS:  # one fixed episode set per scene split x target split, the same for every run and baseline
        split, targets = slot.split("-")
        dirs = [f"sync-{slot}-ep{BUDGET}", f"marginal-{slot}-ep{BUDGET}", f"baseline-random-{slot}"]
        sets = [_episodes(out / "runs" / d) for d in dirs]
        assert sets[0] == sets[1] == sets[2] and len(sets[0]) == 2
        assert {t for _, _, t in sets[0]} <= set(SEEN_TARGETS if targets == "seen" else UNSEEN_TARGETS)
    assert _episodes(out / "runs" / f"sync-val-seen-ep{BUDGET}") != _episodes(
        out / "runs" / f"sync-val-unseen-ep{BUDGET}"
    )

    report = json.loads((out / "report.json").read_text())
    assert report["complete"] and report["missing"] == []
    assert [s["key"] for s in report["slots"]] == list(SLOTS) and report["targets"] == ["seen", "unseen"]
    assert [r["name"] for r in report["runs"]] == ["sync", "marginal"]
    for r in report["runs"]:
        assert r["episodes"] == BUDGET and r["train"]["source"] == f"train @ {BUDGET} ep"
        for slot in SLOTS:
            assert r["eval"][slot]["episodes"] == 2 and r["eval"][slot]["success"]["ci"] is not None
            assert sum(v["n"] for v in r["eval"][slot]["by_target"].values()) == 2
    assert report["baselines"][0]["eval"]["val-unseen"]["episodes"] == 2
    comps = report["comparisons"]
    assert [(c["a"], c["b"], c["split"], c["paired_episodes"]) for c in comps] == [
        ("sync", "marginal", "val, seen classes", 2), ("sync", "marginal", "val, unseen classes", 2),
        ("sync", "marginal", "test, seen classes", 2), ("sync", "marginal", "test, unseen classes", 2)]  # fmt: skip
    assert all(0.0 <= c["success"]["mcnemar"]["p"] <= 1.0 and "significant" in c["statement"] for c in comps)
    within = report["target_splits"]  # seen vs unseen of each run and baseline, per scene split
    assert [(w["name"], w["split"]) for w in within] == [
        (n, s) for n in ("sync", "marginal", "random") for s in ("val", "test")]  # fmt: skip
    assert all(0.0 <= w["fisher_p"] <= 1.0 and w["a_success"][1] == w["b_success"][1] == 2 for w in within)
    md = (out / "report.md").read_text()
    assert (
        "Table II-style: validation: fixed val episodes of the unseen target classes" in md and "0.3603" in md
    )  # the paper's CNN-D
    assert "Which differences are significant" in md and "random agent (reference)" in md
    assert "| Run | Success, seen | Success, unseen | MD-SPL, seen | MD-SPL, unseen |" in md
    assert "Success per target class" in md and "Fisher's exact test" in md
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


STEPS = (
    '[[step]]\nname = "frames"\ncommand = "collect"\nconfig = "collect.toml"\n'
    '[[step]]\nname = "finetune"\ncommand = "finetune-clip"\nconfig = "finetune.toml"\nargs = ["--data", "{frames}"]\n'
)


def _clip_study(tmp_path: Path, eval_extra: str, runs: str) -> Path:
    """A tiny study whose CLIP is made by its collect + finetune-clip steps, on the paper's static-TV task."""
    d = tmp_path / "enc"
    d.mkdir()
    (d / "study.toml").write_text(
        '[study]\nepisodes = 1\ncommon = "common.toml"\n[eval]\nsplits = ["val"]\nepisodes = 1\n'
        f'scenes = {{ val = "FloorPlan221" }}\n{eval_extra}{STEPS}{runs}'
    )
    # the paper's task (static TV, no target classes, one evaluation per split): the study without [eval] targets
    (d / "common.toml").write_text(COMMON.replace('"dynamic"', '"static"').replace('target_split = "seen"\n', ""))
    (d / "clip.toml").write_text('[model]\nencoder = "clip"\ntext = true\n')
    (d / "collect.toml").write_text(
        '[collect]\nscenes = "FloorPlan201,FloorPlan202,FloorPlan203"\npositions_per_scene = 2\nframe_size = 64\n'
        "serial = true\n[emissions]\nemissions = false\n"
    )
    (d / "finetune.toml").write_text(
        '[finetune]\nmodel = "colman-clip-tiny"\nfreeze = "none"\nepochs = 1\n[emissions]\nemissions = false\n'
    )
    return d


def test_study_steps_make_the_clip_its_runs_train_with(tmp_path):
    """collect + finetune-clip as study steps; the CLIP run gets the step's checkpoint; the report says what it is."""
    d = _clip_study(
        tmp_path,
        "",
        '[[run]]\nname = "clip-text"\nconfig = "clip.toml"\npaper = "CLIP-D-WT"\n'
        'args = ["--clip-checkpoint", "{finetune}"]\n',
    )
    out = tmp_path / "out"
    assert main(["study", "run", str(d), "--out", str(out), "--in-process"]) == 0
    clip = out / "runs" / "finetune" / "clip_best.pt"
    assert (out / "done" / "frames.json").is_file() and (out / "done" / "finetune.json").is_file()
    cfg = json.loads((out / "runs" / "clip-text" / "config.json").read_text())
    assert Path(cfg["configs"]["model"]["clip_checkpoint"]) == clip.resolve()
    report = json.loads((out / "report.json").read_text())
    assert report["complete"] and report["runs"][0]["experiment"] == "CLIP-S-WT"
    assert (out / "runs" / "clip-text-val-ep1" / "results.json").is_file()  # no [eval] targets: one per split
    assert [sl["key"] for sl in report["slots"]] == ["val"] and report["target_splits"] == []
    (note,) = report["clip_notes"]
    assert "random initialisation" in note and "not the paper's CLIP" in note
    import torch

    frames = torch.load(clip, map_location="cpu", weights_only=True)["data"]["frames"]
    assert f"on {sum(frames.values())} frames" in note
    before = (out / "commands.jsonl").read_text()
    assert main(["study", "run", str(d), "--out", str(out), "--in-process"]) == 0
    assert (out / "commands.jsonl").read_text() == before  # the steps are not run again


def test_only_a_run_that_names_no_step_starts_without_the_steps(tmp_path):
    """--only cnn trains the CNN run at once: the collect and finetune-clip steps only the CLIP run needs wait."""
    from colman.study.spec import load_spec, steps_needed

    runs = (
        '[[run]]\nname = "cnn"\nconfig = "cnn.toml"\n'
        '[[run]]\nname = "clip"\nconfig = "clip.toml"\nargs = ["--clip-checkpoint", "{finetune}"]\n'
    )
    d = _clip_study(tmp_path, "baselines = []\n", runs)
    (d / "cnn.toml").write_text('[model]\nencoder = "cnn"\n')
    spec = load_spec(d)
    assert steps_needed(spec) == {"frames", "finetune"}
    assert steps_needed(spec, "clip") == {"frames", "finetune"}  # {finetune}, and finetune's own {frames}
    assert steps_needed(spec, "cnn") == set()
    out = tmp_path / "out"
    assert main(["study", "run", str(d), "--out", str(out), "--only", "cnn", "--in-process"]) == 0
    assert final_checkpoint(out, "cnn")[0] == 1
    assert (out / "runs" / "cnn-val-ep1" / "results.json").is_file()
    assert not (out / "done" / "frames.json").exists() and not (out / "data").exists()
    assert not (out / "runs" / "finetune").exists()
