"""colman study with seeds: 2 configurations x 2 seeds, killed in the second configuration's first seed and
resumed; the report's across-seed statistics against the per-seed values it reports beside them."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from colman.cli.app import main
from colman.study.runner import final_checkpoint
from study_folder import write_study

BUDGET = 4
UNITS = ("sync-s1", "sync-s2", "marginal-s1", "marginal-s2")

SPEC = f"""
[study]
title = "tiny heads, two seeds"
episodes = {BUDGET}
common = "common.toml"
seeds = [1, 2]

[eval]
splits = ["val"]
episodes = 3
scenes = {{ val = "FloorPlan221" }}

[[run]]
name = "sync"
config = "sync.toml"

[[run]]
name = "marginal"
config = "marginal.toml"
"""

COMMON = """
[task]
scenes = "FloorPlan201"
scene_type = "dynamic"
max_agent_steps = 24

[train]
serial = true
checkpoint_every = 1
log_every = 1
val_every = 2
val_episodes = 1
val_scenes = "FloorPlan221"

[emissions]
emissions = false
"""


def _study(tmp_path: Path) -> Path:
    return write_study(
        tmp_path,
        "seeds",
        {
            "study.toml": SPEC,
            "common.toml": COMMON,
            "sync.toml": '[model]\nhead = "sync"\n',
            "marginal.toml": '[model]\nhead = "marginal"\n',
        },
    )


def _episodes(run_dir: Path) -> list[tuple[str, int]]:
    rows = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    return sorted((r["scene"], r["index"]) for r in rows)


def test_a_seeded_study_trains_each_seed_resumes_after_a_kill_and_reports_over_seeds(tmp_path, capsys):
    spec, out = _study(tmp_path), tmp_path / "out"
    cmd = [sys.executable, "-m", "colman.cli.app", "study", "run", str(spec), "--out", str(out), "--in-process"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    third = out / "runs" / "marginal-s1" / "checkpoints" / "ep0000001.pt"
    try:
        deadline = time.monotonic() + 600
        while not third.is_file():  # both seeds of sync trained and scored, marginal's first seed has begun
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the study never reached marginal's first seed"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    stopped_at, _ = final_checkpoint(out, "marginal-s1")
    assert 1 <= stopped_at < BUDGET
    assert not (out / "runs" / "marginal-s2").exists()

    capsys.readouterr()
    assert main(["study", "status", str(spec), "--out", str(out)]) == 0
    status = capsys.readouterr().out
    assert "done     train  sync-s2" in status and "partial  train  marginal-s1" in status
    assert "todo     train  marginal-s2" in status

    assert main(["study", "run", str(spec), "--out", str(out), "--in-process"]) == 0
    for unit in UNITS:
        assert final_checkpoint(out, unit)[0] == BUDGET
    assert len((out / "runs" / "marginal-s1" / "resumes.jsonl").read_text().splitlines()) == 1  # it continued
    assert not (out / "runs" / "sync-s1" / "resumes.jsonl").exists()  # a finished seed is not retrained
    for unit in UNITS:  # each seed's run trained with its own seed, every seed scored on the same fixed episodes
        seed = int(unit[-1])
        assert json.loads((out / "configs" / f"{unit}.json").read_text())["run"]["seed"] == seed
        stored = json.loads((out / "runs" / unit / "config.json").read_text())
        assert stored["configs"]["run"]["seed"] == seed
    sets = [_episodes(out / "runs" / f"{u}-val-ep{BUDGET}") for u in UNITS]
    assert all(s == sets[0] for s in sets) and len(sets[0]) == 3

    report = json.loads((out / "report.json").read_text())
    assert report["complete"] and report["seeds"] == [1, 2]
    assert [(r["name"], r["config"], r["seed"]) for r in report["runs"]] == [
        ("sync-s1", "sync", 1), ("sync-s2", "sync", 2), ("marginal-s1", "marginal", 1), ("marginal-s2", "marginal", 2)
    ]  # fmt: skip
    units = {r["name"]: r for r in report["runs"]}
    for conf in report["configurations"]:
        for key in ("success", "md_spl"):
            m = conf["eval"]["val"][key]
            values = [units[f"{conf['name']}-s{s}"]["eval"]["val"][key]["mean"] for s in (1, 2)]
            assert [p["value"] for p in m["per_seed"]] == values and [p["seed"] for p in m["per_seed"]] == [1, 2]
            # two seeds: mean (a + b) / 2; 95% half-width t_{1} s / sqrt(2) = 12.706 |a - b| / 2
            assert m["mean"] == (values[0] + values[1]) / 2 or math.isclose(m["mean"], sum(values) / 2)
            assert math.isclose(m["ci"], 12.7062047 * abs(values[0] - values[1]) / 2, rel_tol=1e-6, abs_tol=1e-12)
    (welch,) = report["seed_comparisons"]
    assert (welch["a"], welch["b"], welch["seeds"]) == ("sync", "marginal", [2, 2])
    (pooled,) = report["comparisons"]
    assert pooled["paired_episodes"] == 2 * 3 and pooled["split"] == "val, seeds pooled"  # seeds x episodes
    md = (out / "report.md").read_text()
    assert "**sync** (over seeds 1, 2)" in md and "| sync, seed 2 (4 training ep, 3 ep) |" in md
    assert "### Across seeds (Welch's t-test on the per-seed means)" in md
    assert "sync vs marginal, val (2 seeds each, mean ± 95% CI over seeds)" in md
    assert "### Per episode, seeds pooled" in md
    # coordination: SYNC's mixture on the fixed episodes and over its validation rounds; the marginal head has none
    assert 0.5 <= units["sync-s1"]["eval"]["val"]["mixture_max_weight"]["mean"] <= 1.0
    assert units["marginal-s1"]["eval"]["val"]["mixture_max_weight"] is None
    assert 0.0 <= units["marginal-s1"]["eval"]["val"]["expert_joint_agreement"]["mean"] <= 1.0
    assert "## Coordination: the joint policy on the fixed episodes" in md
    assert report["coordination_figure"] == "figures/coordination.png" and "figures/coordination.png" in md
    assert (out / "figures" / "coordination.png").read_bytes()[:4] == b"\x89PNG"

    before = (out / "commands.jsonl").read_text()
    assert main(["study", "run", str(spec), "--out", str(out), "--in-process", "--only", "sync"]) == 0
    assert (out / "commands.jsonl").read_text() == before  # --only a configuration: its seeds are done, nothing runs
