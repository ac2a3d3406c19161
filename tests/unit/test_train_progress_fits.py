"""The train progress bar keeps its count, its rate and its ETA whole at 80 columns (the words give way)."""

from __future__ import annotations

import io
import re

from rich.console import Console

import colman.rl.progress
from colman.rl.progress import TrainProgress


class _Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def perf_counter(self) -> float:
        return self.now


def test_the_train_bar_keeps_count_rate_and_eta_at_80_columns(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(colman.rl.progress, "time", clock)
    for width in (80, 100):
        console = Console(file=io.StringIO(), width=width)
        with TrainProgress(3000, 100, console=console) as bar:
            bar.update(101, 4000, 1.0)
            clock.now += 30.0
            bar.update(112, 6220, 1.0, 0.52)  # 74 agent-steps/s over 30 s
        lines = [x for x in console.file.getvalue().splitlines() if x.strip()]
        assert len(lines) == 1 and len(lines[0]) <= width, lines
        line = lines[0]
        assert "112/3000" in line and "74 agent-steps/s" in line, line
        # the elapsed time and the ETA, whole (rich's own clock: the ETA may not be known yet, as wide)
        assert len(re.findall(r"\d+:\d\d:\d\d \S:\S\S:\S\S$", line)) == 1, line
        if width == 100:
            assert "policy alone 0.52" in line, line
