"""The Python examples of the user docs run as written (a researcher copies them), and the recordings page's
option table gives RecordConfig's real defaults."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from colman.config.record import RecordConfig

DOCS = Path(__file__).resolve().parents[2] / "docs"


def python_blocks(page: str, after: str | None = None) -> str:
    text = (DOCS / page).read_text()
    if after is not None:
        text = text[text.index(after) :]
    return "\n".join(re.findall(r"```python\n(.*?)```", text, flags=re.S))


@pytest.mark.parametrize(
    ("page", "after", "made"),
    [
        ("library.md", None, []),
        ("recordings.md", "## Library", ["out/FloorPlan226-dynamic-000.gif", "out/index.json", "map.png"]),
        ("simulator.md", "## Using it", []),
    ],
)
def test_python_example_runs_as_written(tmp_path, page, after, made):
    code = python_blocks(page, after)
    assert code.strip()
    (tmp_path / "example.py").write_text(code)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    res = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    for name in made:
        assert (tmp_path / name).is_file(), name


def test_recording_options_table_gives_the_real_defaults():
    text = (DOCS / "recordings.md").read_text()
    rows = dict(re.findall(r"^\| `(--record[^`]*)` \| ([^|]+) \|", text, flags=re.M))
    d = RecordConfig()
    assert rows["--record N"].strip() == str(d.episodes)
    assert rows["--record-failures"].strip() == ("off" if not d.failures else "on")
    assert rows["--record-format gif\\|mp4"].strip() == d.format
    assert rows["--record-size PX"].strip() == str(d.size)
    assert float(rows["--record-fps F"]) == d.fps
