"""``colman collect`` as a user runs it: resuming a named run, a file as --out, the options that
change the frames but were not part of the resume check."""

from __future__ import annotations

import json

import pytest

from colman.cli.app import main
from colman.config.collect import CollectConfig
from colman.config.sim import SimConfig
from colman.data import dataset as ds
from colman.data.collect import collect_dataset

SCENES = "FloorPlan201,FloorPlan202,FloorPlan203"


def _args(tmp_path, *extra: str) -> list[str]:
    return ["collect", "--scenes", SCENES, "--positions-per-scene", "1", "--size", "32", "--serial", "--no-progress",
            "--runs-dir", str(tmp_path / "runs"), "--no-emissions", *extra]  # fmt: skip


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_rerunning_a_named_collection_resumes_its_dataset(tmp_path, capsys, monkeypatch):
    """The docs' resume ("run the same command again") with --name and the default --out RUN_DIR/dataset: it used
    to fail with "pass --resume", an option collect does not have."""
    import colman.data.commands as commands

    def stop_after_one(msg):
        if msg[0] == "shard":
            raise KeyboardInterrupt  # Ctrl-C after the first finished shard

    def interrupted(*a, **kw):
        return collect_dataset(*a, **{**kw, "on_event": stop_after_one})

    monkeypatch.setattr(commands, "collect_dataset", interrupted)
    assert main(_args(tmp_path, "--name", "c")) == 130
    monkeypatch.setattr(commands, "collect_dataset", collect_dataset)
    said = capsys.readouterr()
    assert "running the same command again" in said.out + said.err  # the interrupted run says how to resume
    data = tmp_path / "runs" / "c" / "dataset"
    assert len(ds.read_manifest(data)["shards"]) == 1
    capsys.readouterr()
    assert main(_args(tmp_path, "--name", "c")) == 0
    m = ds.read_manifest(data)
    assert m["complete"] and len(m["shards"]) == 3
    assert (tmp_path / "runs" / "c" / "resumes.jsonl").is_file()
    # with other options it is refused before anything is written, naming what differs
    capsys.readouterr()
    before = (data / ds.MANIFEST).read_bytes()
    assert main(_args(tmp_path, "--name", "c", "--turns", "4")) == 2
    line = _one_error_line(capsys)
    assert "turns" in line and "--resume" not in line
    assert (data / ds.MANIFEST).read_bytes() == before


def test_a_run_of_another_command_is_not_taken_over(tmp_path, capsys):
    other = tmp_path / "runs" / "t"
    other.mkdir(parents=True)
    (other / "config.json").write_text(json.dumps({"kind": "train"}))
    assert main(_args(tmp_path, "--name", "t")) == 2
    line = _one_error_line(capsys)
    assert "already exists" in line and "--resume" not in line and "--name" in line
    assert sorted(p.name for p in other.iterdir()) == ["config.json"]


def test_a_file_as_out_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    assert main(_args(tmp_path, "--out", str(f))) == 2
    assert "--out" in _one_error_line(capsys)
    assert f.read_text() == "mine"


def test_an_out_under_a_file_and_a_file_to_verify_are_one_line_errors(tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    assert main(_args(tmp_path, "--out", str(f / "data"))) == 2
    line = _one_error_line(capsys)
    assert "--out" in line and "is a file, not a folder" in line
    assert f.read_text() == "mine" and not (tmp_path / "runs").exists()  # no run directory either
    assert main(["collect", "--verify", str(f)]) == 2
    assert "is a file, not a folder" in _one_error_line(capsys)


def test_resume_with_other_visible_agents_is_refused(tmp_path):
    """--no-visible-agents changes every frame with the static agent in view; it must be part of the plan."""
    cfg = CollectConfig(scenes=SCENES, positions_per_scene=1, frame_size=32, serial=True, progress=False)
    out = tmp_path / "d"
    collect_dataset(cfg, SimConfig(visible_agents=False), seed=1, out=out, log=lambda s: None)
    assert ds.read_manifest(out)["plan"]["sim"]["visible_agents"] is False
    with pytest.raises(Exception, match="sim differ"):
        collect_dataset(cfg, SimConfig(), seed=1, out=out, log=lambda s: None)


def test_a_dataset_from_before_visible_agents_was_recorded_still_resumes(tmp_path):
    cfg = CollectConfig(scenes=SCENES, positions_per_scene=1, frame_size=32, serial=True, progress=False)
    out = tmp_path / "d"
    collect_dataset(cfg, SimConfig(), seed=1, out=out, log=lambda s: None)
    m = ds.read_manifest(out)
    del m["plan"]["sim"]["visible_agents"]  # as colman wrote it before
    m["shards"] = m["shards"][:1]
    m["complete"] = False
    ds.write_manifest(out, m)
    res = collect_dataset(cfg, SimConfig(), seed=1, out=out, log=lambda s: None)
    assert res.complete and res.frames_total == 36


def test_an_interrupted_unnamed_collection_names_the_out_to_resume_with(tmp_path, capsys, monkeypatch):
    """Without --name and --out the dataset is in a generated run's folder: the same command would start a new
    run and a new dataset, so the hint must name --out."""
    import colman.data.commands as commands

    def stop(msg):
        if msg[0] == "shard":
            raise KeyboardInterrupt

    monkeypatch.setattr(commands, "collect_dataset", lambda *a, **kw: collect_dataset(*a, **{**kw, "on_event": stop}))
    assert main(_args(tmp_path)) == 130
    (run,) = (tmp_path / "runs").iterdir()
    assert f"--out {run / 'dataset'}" in capsys.readouterr().out


def test_a_named_collect_run_of_another_dataset_is_not_reopened(tmp_path, capsys):
    assert main(_args(tmp_path, "--name", "c", "--out", str(tmp_path / "a"))) == 0
    capsys.readouterr()
    before = sorted(p.name for p in (tmp_path / "runs" / "c").iterdir())
    assert main(_args(tmp_path, "--name", "c", "--out", str(tmp_path / "b"))) == 2
    line = _one_error_line(capsys)
    assert "already exists" in line and str(tmp_path / "a") in line and not (tmp_path / "b").exists()
    assert sorted(p.name for p in (tmp_path / "runs" / "c").iterdir()) == before
    assert main(_args(tmp_path, "--name", "c", "--out", str(tmp_path / "a"))) == 0  # the same command: resumed
    assert "this run collected 0 frames" in capsys.readouterr().out


def test_a_killed_manifest_write_leaves_nothing_in_the_way(tmp_path):
    """kill -9 while the manifest was written leaves its temporary file next to it (or alone, for the very first
    write): the folder must still resume, and the temporary file go."""
    cfg = CollectConfig(scenes=SCENES, positions_per_scene=1, frame_size=32, serial=True, progress=False)
    first = tmp_path / "first"
    first.mkdir()
    (first / ".collect.lock").write_text("")
    (first / ".manifest.json.k1ll.tmp").write_text('{"format": "colm')
    assert collect_dataset(cfg, SimConfig(), seed=1, out=first, log=lambda s: None).complete
    later = tmp_path / "later"
    collect_dataset(cfg, SimConfig(), seed=1, out=later, log=lambda s: None)
    (later / ".manifest.json.k1ll.tmp").write_text("{")
    assert collect_dataset(cfg, SimConfig(), seed=1, out=later, log=lambda s: None).complete
    for d in (first, later):
        assert sorted(p.name for p in d.iterdir()) == [".collect.lock", "manifest.json", "shards"]


def test_an_ai2thor_collection_that_cannot_start_writes_nothing(tmp_path, capsys):
    """It left a run and a manifest behind, and the folder then refused an embedded collection ('other settings')."""
    out = tmp_path / "d"
    args = _args(tmp_path, "--out", str(out))
    assert main([*args, "--backend", "ai2thor", "--thor-build", str(tmp_path / "no-build")]) == 2
    assert "AI2-THOR cannot start" in _one_error_line(capsys)
    assert not out.exists() and not (tmp_path / "runs").exists()
