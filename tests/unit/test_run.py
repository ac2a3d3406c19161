"""Run directories: contents, no silent overwrite, resume, metric logs."""

from __future__ import annotations

import json

import pytest

from colman.config import RunConfig, SimConfig
from colman.errors import ColmanError, RunExistsError
from colman.tracking.logger import read_metrics
from colman.tracking.run import open_run, read_run_config


def configs(tmp_path, name="exp1"):
    return {"run": RunConfig(name=name, runs_dir=str(tmp_path / "runs")), "sim": SimConfig(size=64)}


def test_run_directory_contents(tmp_path):
    with open_run("train", configs(tmp_path)) as run:
        run.log(10, {"train/success": 0.5, "loss/policy": 1.25})
        run.log(20, {"train/success": 0.75})
        run.logger.flush()
        run_dir = run.dir
    assert run_dir == tmp_path / "runs" / "exp1"
    cfg = read_run_config(run_dir)
    assert cfg["kind"] == "train" and cfg["configs"]["sim"]["size"] == 64 and cfg["configs"]["run"]["name"] == "exp1"
    git = (run_dir / "git.txt").read_text()
    assert git.startswith("revision: ") and "state: " in git  # the tests run from a checkout
    rows = list(read_metrics(run_dir))
    assert [r["step"] for r in rows] == [10, 20] and rows[0]["train/success"] == 0.5
    events = list((run_dir / "tb").glob("events.out.tfevents.*"))
    assert events, "TensorBoard event file missing"
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"))
    acc.Reload()
    assert [e.value for e in acc.Scalars("train/success")] == [0.5, 0.75]


def test_existing_run_is_never_overwritten(tmp_path):
    with open_run("train", configs(tmp_path)) as run:
        (run.dir / "checkpoint.pt").write_bytes(b"precious")
    before = (tmp_path / "runs" / "exp1" / "config.json").read_bytes()
    with pytest.raises(RunExistsError, match="--resume"):
        with open_run("train", configs(tmp_path)):
            pass
    assert (tmp_path / "runs" / "exp1" / "checkpoint.pt").read_bytes() == b"precious"
    assert (tmp_path / "runs" / "exp1" / "config.json").read_bytes() == before


def test_resume_reopens_and_appends(tmp_path):
    with open_run("train", configs(tmp_path)) as run:
        run.log(1, {"x": 1.0})
    with open_run("train", configs(tmp_path), resume=True) as run:
        assert run.resumed
        run.log(2, {"x": 2.0})
    rows = list(read_metrics(tmp_path / "runs" / "exp1"))
    assert [r["x"] for r in rows] == [1.0, 2.0]
    assert (tmp_path / "runs" / "exp1" / "resumes.jsonl").read_text().count("\n") == 1
    with pytest.raises(ColmanError, match="no such run"):
        with open_run("train", configs(tmp_path, "nope"), resume=True):
            pass


def test_generated_names_are_unique(tmp_path):
    cfg = {"run": RunConfig(runs_dir=str(tmp_path / "runs"))}
    with open_run("eval", cfg, default_name="expert") as a, open_run("eval", cfg, default_name="expert") as b:
        assert a.dir != b.dir and a.name.startswith("expert-") and b.name.startswith("expert-")


@pytest.mark.parametrize("bad", ["../escape", "a/b", "", " spaces "])
def test_bad_run_names(tmp_path, bad):
    with pytest.raises(ColmanError):
        with open_run("train", configs(tmp_path, bad or None) if bad else {"run": RunConfig(name="..")}):
            pass


def test_torn_metric_line_is_skipped(tmp_path):
    p = tmp_path / "metrics.jsonl"
    p.write_text(json.dumps({"step": 1, "a": 1.0}) + "\n" + '{"step": 2, "a"')
    assert [r["step"] for r in read_metrics(p)] == [1]


def test_resume_removes_temporary_files_of_killed_writers(tmp_path):
    with open_run("train", configs(tmp_path)) as run:
        (run.dir / "checkpoints").mkdir()
        (run.dir / "checkpoints" / "last.pt").write_bytes(b"intact")
        (run.dir / "checkpoints" / ".last.pt.abc123.tmp").write_bytes(b"torn")
    with open_run("train", configs(tmp_path), resume=True) as run:
        assert sorted(p.name for p in (run.dir / "checkpoints").iterdir()) == ["last.pt"]
        assert (run.dir / "checkpoints" / "last.pt").read_bytes() == b"intact"
