"""A job whose standard output is closed (its reader exited) runs to its end and says so on stderr.

Before colman.cli.streams, click and rich turned the first write after the reader went away into a silent exit
with status 1: finetune-clip died before writing a checkpoint, eval before making its run.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys

import pytest

from colman.cli import streams
from colman.data.synthetic import write_synthetic_dataset

TINY = {"embed_dim": 32, "vision_cfg": {"image_size": 32, "layers": 2, "width": 32, "patch_size": 8, "head_width": 16},
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 2}}  # fmt: skip


def _closed_stdout(*args: str) -> tuple[int, str]:
    """Run ``colman ARGS`` with a stdout pipe whose reader has gone; (exit status, stderr)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    p = subprocess.Popen([sys.executable, "-m", "colman.cli.app", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=env)  # fmt: skip
    p.stdout.close()  # type: ignore[union-attr]
    err = p.stderr.read().decode()  # type: ignore[union-attr]
    return p.wait(timeout=300), err


def test_finetune_with_a_closed_stdout_still_writes_its_checkpoint(tmp_path):
    cfg = tmp_path / "colman-test-tiny.json"
    cfg.write_text(json.dumps(TINY))
    data = write_synthetic_dataset(tmp_path / "data", scenes=5, frames_per_scene=16)
    rc, err = _closed_stdout("finetune-clip", "--data", str(data), "--model", str(cfg), "--runs-dir",
                             str(tmp_path / "runs"), "--name", "ft", "--no-emissions", "--batch-size", "16",
                             "--epochs", "1")  # fmt: skip
    assert rc == 0, err
    assert "Traceback" not in err
    assert "standard output was closed" in err and "its files are complete" in err
    assert (tmp_path / "runs" / "ft" / "clip_best.pt").is_file()
    assert json.loads((tmp_path / "runs" / "ft" / "metrics.json").read_text())


def test_eval_with_a_closed_stdout_writes_its_results(tmp_path):
    rc, err = _closed_stdout("eval", "--agent", "expert", "--split", "val", "--scenes", "FloorPlan221", "--episodes",
                             "1", "--name", "ev", "--runs-dir", str(tmp_path / "runs"), "--no-emissions")  # fmt: skip
    assert rc == 0, err
    assert "standard output was closed" in err
    results = json.loads((tmp_path / "runs" / "ev" / "results.json").read_text())
    assert results["episodes"] == 1 and results["summary"]["all"]["success"]["mean"] == 1.0  # the expert lifts it


def test_help_into_a_closed_pipe_needs_no_note():
    rc, err = _closed_stdout("train", "--help")
    assert rc == 0 and err == ""


def test_a_broken_pipe_silences_the_stream_and_nothing_after_fails():
    r, w = os.pipe()
    os.close(r)
    raw = os.fdopen(w, "w", buffering=1)
    g = streams._Guarded(raw)  # type: ignore[arg-type]
    assert g.write("a line\n") == len("a line\n") and g.broken  # EPIPE: silenced, the caller sees a full write
    assert g.write("more\n") == 5
    g.flush()
    raw.close()  # its file descriptor now points at /dev/null: closing flushes without an error


def test_other_write_errors_are_not_swallowed():
    class Full(io.StringIO):
        def write(self, text: str) -> int:
            raise OSError(28, "No space left on device")

    g = streams._Guarded(Full())  # type: ignore[arg-type]
    with pytest.raises(OSError, match="No space"):
        g.write("x")
    assert not g.broken
