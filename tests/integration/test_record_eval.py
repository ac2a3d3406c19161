"""``colman eval --record N / --record-failures`` end to end on the embedded simulator."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from colman.cli.app import main


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("episodes")  # fixed episodes generated once for the module


@pytest.fixture
def run_eval(cache):
    def run(tmp_path, *args: str) -> int:
        return main(["eval", "--no-emissions", "--runs-dir", str(tmp_path / "runs"), "--episodes-dir", str(cache),
                     "--scenes", "FloorPlan226", "--scene-type", "static", *args])  # fmt: skip

    return run


def rows(run):
    return [json.loads(x) for x in (run / "episodes.jsonl").read_text().splitlines()]


def test_record_first_episode_and_metrics_unchanged(tmp_path, capsys, run_eval):
    assert run_eval(tmp_path, "--agent", "expert", "--episodes", "2", "--name", "plain") == 0
    assert run_eval(tmp_path, "--agent", "expert", "--episodes", "2", "--name", "rec", "--record", "1",
                    "--record-size", "64") == 0  # fmt: skip
    assert "recorded 1 episodes (GIF)" in capsys.readouterr().out
    plain, rec = tmp_path / "runs" / "plain", tmp_path / "runs" / "rec"
    assert rows(plain) == rows(rec)  # recording does not change an episode
    assert not (plain / "recordings").exists()
    gifs = sorted(p.name for p in (rec / "recordings").glob("*.gif"))
    assert gifs == ["FloorPlan226-static-000.gif"]
    first = rows(rec)[0]
    with Image.open(rec / "recordings" / gifs[0]) as im:
        assert im.n_frames == first["ep_length"] // 2 + 1
        w, h = im.size
    assert h >= 64 + 14 and h % 2 == 0 and w > 2 * 64
    index = json.loads((rec / "recordings" / "index.json").read_text())
    assert [e["file"] for e in index["recordings"]] == gifs and index["recordings"][0]["success"] == 1.0
    assert json.loads((rec / "config.json").read_text())["configs"]["record"]["episodes"] == 1


def test_record_failures_over_worker_processes_keeps_the_first_n(tmp_path, capsys, run_eval):
    args = ["--agent", "random", "--episodes", "12", "--max-agent-steps", "10", "--record-size", "64"]
    assert run_eval(tmp_path, *args, "--workers", "2", "--record-failures", "--record", "2", "--name", "f") == 0
    assert "recorded 2 failed episodes" in capsys.readouterr().out
    run = tmp_path / "runs" / "f"
    failed = [r for r in rows(run) if r["success"] < 1.0]
    want = [f"{r['scene']}-{r['scene_type']}-{r['index']:03d}.gif" for r in failed[:2]]
    assert sorted(p.name for p in (run / "recordings").glob("*.gif")) == sorted(want)
    for name in want:
        with Image.open(run / "recordings" / name) as im:
            assert im.n_frames == 10 // 2 + 1


def test_record_mp4_or_gif_with_a_note(tmp_path, capsys, run_eval):
    from colman.evaluation.recording_media import mp4_encoder

    assert run_eval(tmp_path, "--agent", "expert", "--episodes", "1", "--name", "m", "--record", "1",
                    "--record-format", "mp4", "--record-size", "64") == 0  # fmt: skip
    out = capsys.readouterr().out
    files = list((tmp_path / "runs" / "m" / "recordings").glob("FloorPlan226-*"))
    if mp4_encoder() is None:
        assert "no MP4 encoder" in out and [p.suffix for p in files] == [".gif"]
    else:
        assert [p.suffix for p in files] == [".mp4"] and files[0].stat().st_size > 1000


@pytest.mark.parametrize(
    "args, words",
    [(["--record", "-1"], "record"), (["--record-format", "avi"], "avi"), (["--record-size", "10"], "record")],
)
def test_bad_record_options_are_one_line_exit_2_and_create_no_run(tmp_path, capsys, run_eval, args, words):
    assert run_eval(tmp_path, "--agent", "expert", "--episodes", "1", "--name", "bad", *args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and words in err and len(err.splitlines()) == 1
    assert not (tmp_path / "runs" / "bad").exists()
