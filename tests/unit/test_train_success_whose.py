"""Training success says whose it is: during the DAgger warm start the expert acts, so the policy's own success
(episodes without an expert step) is logged, drawn and shown beside the success of all episodes."""

from __future__ import annotations

import io
import json
from pathlib import Path

from rich.console import Console

from colman.cli.app import main
from colman.evaluation.plots import _figure, figure_specs
from colman.rl.counters import EpisodeLog
from colman.rl.loop import _Window
from colman.rl.progress import TrainProgress
from colman.tracking.logger import read_metrics


def _log(episode: int, success: float, expert_steps: int) -> EpisodeLog:
    return EpisodeLog(episode=episode, metrics={"success": success}, agent_steps=20, expert_steps=expert_steps)


def test_a_log_row_holds_the_success_of_the_episodes_the_policy_played_alone():
    window = _Window()
    window.rows = [_log(0, 1.0, 3), _log(1, 1.0, 0), _log(2, 0.0, 0), _log(3, 1.0, 7)]
    row = window.flush()
    assert row["train/success"] == 0.75  # all episodes, the expert's steps included
    assert row["train/success_policy_alone"] == 0.5 and row["train/policy_alone_episodes"] == 2.0
    window.rows = [_log(4, 1.0, 2), _log(5, 1.0, 9)]
    row = window.flush()
    assert row["train/policy_alone_episodes"] == 0.0 and "train/success_policy_alone" not in row  # none: no mean


def test_the_bar_labels_both_successes():
    with TrainProgress(total=10, done=0) as bar:
        bar.update(3, 60, 1.0, None)  # the warm start: no episode of the policy alone yet
        bar.update(10, 200, 0.9, 0.25)
        assert bar._progress is not None
        out = Console(file=io.StringIO(), width=200)
        out.print(bar._progress.make_tasks_table(bar._progress.tasks))
    text = " ".join(out.file.getvalue().split())
    assert "success(100) 0.90 policy alone 0.25" in text


def _run(tmp_path, name: str, scene_type: str, rows: list[dict]) -> Path:
    run = tmp_path / name
    run.mkdir()
    cfg = {"kind": "train", "configs": {"task": {"scene_type": scene_type}}}
    (run / "config.json").write_text(json.dumps(cfg))
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return run


def test_figures_draw_the_policy_alone_beside_all_episodes_and_figure_5_says_what_it_draws(tmp_path):
    rows = [{"step": s, "train/success": 1.0 - s / 100, "train/success_policy_alone": s / 100} for s in (10, 20)]
    static = [_run(tmp_path, n, "static", rows) for n in ("a", "b")]
    specs = {name: (runs, title) for name, runs, _, title in figure_specs(static)}
    assert "dynamic" not in specs["fig5.png"][1] and "static" in specs["fig5.png"][1]
    dynamic = _run(tmp_path, "c", "dynamic", rows)
    specs = {name: (runs, title) for name, runs, _, title in figure_specs([*static, dynamic])}
    assert [p.name for p in specs["fig5.png"][0]] == ["c"] and "dynamic scenes" in specs["fig5.png"][1]
    for _, runs, panels, _ in figure_specs([*static, dynamic])[:2]:  # Figures 5 and 6
        fig = _figure(runs, panels, "t", window=1)
        accuracy = fig.axes[0]
        assert "accuracy" in accuracy.get_title()
        styles = [line.get_linestyle() for line in accuracy.lines]
        assert styles.count("-") == len(runs) and styles.count("--") == len(runs)  # all episodes, policy alone
        legend = accuracy.get_legend()
        assert legend is not None and {t.get_text() for t in legend.get_texts()} == {"all episodes", "policy alone"}


def test_metrics_of_a_warm_started_run_say_whose_success_it_is(tmp_path):
    toy = tmp_path / "toy.toml"
    toy.write_text('[train]\nproblem = "toy"\n')
    args = ["train", "--config", str(toy), "--serial", "--episodes", "8", "--warm-episodes", "4", "--expert-prob",
            "1.0", "--log-every", "4", "--val-every", "0", "--no-emissions", "--no-progress",
            "--runs-dir", str(tmp_path / "runs"), "--name", "t"]  # fmt: skip
    assert main(args) == 0
    rows = {r["step"]: r for r in read_metrics(tmp_path / "runs" / "t") if "train/success" in r}
    alone = rows[4]["train/policy_alone_episodes"]
    assert alone < 4 and ("train/success_policy_alone" in rows[4]) == (alone > 0)  # episode 0: the expert's alone
    assert rows[8]["train/policy_alone_episodes"] == 4.0
    assert abs(rows[8]["train/success_policy_alone"] - rows[8]["train/success"]) < 1e-9  # the warm start is over
