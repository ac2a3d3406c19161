"""The training progress bar's agent-steps/s: measured over the logged episodes' time, never over a burst."""

from __future__ import annotations

from colman.rl import progress as progress_mod
from colman.rl.progress import TrainProgress


def _sps(bar: TrainProgress) -> str:
    assert bar._progress is not None
    return bar._progress.tasks[0].fields["sps"]


def test_a_burst_of_episodes_logged_at_once_shows_no_rate():
    # the batched learner logs the episodes of one update together: 8 episodes of 30 agent-steps within
    # microseconds gave "754079 agent-steps/s"
    with TrainProgress(total=8, done=0) as bar:
        for k in range(1, 9):
            bar.update(k, 30 * k, 0.5)
        assert _sps(bar) == "-"


def test_the_rate_is_agent_steps_over_the_time_since_the_first_logged_episode(monkeypatch):
    clock = iter([100.0, 100.0, 102.0])  # construction, first episode, an episode 2 s later
    monkeypatch.setattr(progress_mod.time, "perf_counter", lambda: next(clock))
    bar = TrainProgress(total=3, done=0)
    bar.update(1, 40, 0.0)
    bar.update(2, 240, 0.0)  # 200 agent-steps in 2 s
    assert _sps(bar) == "100"
