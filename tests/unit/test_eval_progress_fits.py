"""The eval progress bar keeps its count, elapsed time and ETA at 80 columns, and the command says how many
episodes it scores, the quick way, and the time it expects, before the long part."""

from __future__ import annotations

import io

from rich.console import Console

from colman.cli.app import main
from colman.evaluation.runner import _progress, plan_line


def test_the_bar_keeps_count_and_times_at_80_columns():
    for width in (60, 80):
        console = Console(file=io.StringIO(), width=width)
        progress = _progress(console)
        for name in ("fixed episodes (generated once, then cached)", "eval checkpoint runs/CNN-D-20261224-101500/"
                     "checkpoints/last.pt"):  # fmt: skip
            progress.advance(progress.add_task(name, total=1000), 92)
        console.print(progress.make_tasks_table(progress.tasks))
        lines = console.file.getvalue().splitlines()
        assert len(lines) == 2 and all(len(line) <= width for line in lines)
        assert all("92/1000" in line and "0:00:00" in line and "-:--:--" in line for line in lines), lines


def test_the_plan_says_the_count_and_the_quick_way_when_the_default_is_long():
    scenes = [f"FloorPlan{i}" for i in range(221, 226)]
    episodes = [{"scene": s} for s in scenes for _ in range(200)]
    line = plan_line("checkpoint runs/x/checkpoints/last.pt", episodes, scenes, per_scene_default=True)
    assert line.startswith("scoring checkpoint runs/x/checkpoints/last.pt on 1000 episodes (200 per scene x 5")
    assert "--episodes 20" in line and "100 episodes" in line
    assert "--episodes" not in plan_line("expert", episodes, scenes, per_scene_default=False)  # --episodes given


def test_the_expected_time_is_said_after_the_first_episodes(tmp_path, capsys):
    code = main(["eval", "--agent", "expert", "--scenes", "FloorPlan221", "--episodes", "14", "--runs-dir",
                 str(tmp_path / "runs"), "--no-emissions", "--episodes-dir", str(tmp_path / "c")])  # fmt: skip
    assert code == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "scoring expert on 14 episodes (FloorPlan221)" in out
    assert "expected: about" in out and "for all 14 (10 took" in out
