"""``colman eval`` as a library function: fixed episodes -> agent -> metrics -> run directory and tables.

The run directory (``runs/<name>/``, see :mod:`colman.tracking.run`) receives:

- ``results.json``: what was scored (agent, split, scenes, scene type, episode source) and the summary:
  per bin (all, easy, medium, hard) the count and mean / 95% CI of every metric, plus the wall time;
- ``results.csv``: the same summary, one row per bin and metric;
- ``episodes.jsonl``: one record per episode (scene, index, every metric, the expert's optimum);
- ``episodes.json``: the episode set itself, replayable with ``--episodes-file``;
- ``metrics.jsonl`` / TensorBoard: ``eval/<metric>`` means at step 0.
"""

from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console

from colman.config import SimConfig, TaskConfig
from colman.config.eval import EvalConfig
from colman.config.run import RunConfig
from colman.config.settings import EvalSettings
from colman.errors import ConfigError
from colman.evaluation.agents import Agent, make_agent
from colman.evaluation.evaluator import evaluate
from colman.evaluation.recording import make_recorder
from colman.evaluation.tables import cell, csv_text, rich_table
from colman.scenes import resolve_scenes, split_scenes
from colman.tablefit import duration, fitting_progress
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import episode_key, fixed_episodes, load_episodes
from colman.tasks.episodes import write_episode_file
from colman.tasks.metrics import summarize
from colman.tracking.atomic import atomic_open, atomic_write_text
from colman.tracking.run import open_run

#: Episodes after which the command says the time it expects for all of them (measured on those).
EXPECT_AFTER = 10
#: A total above this, from the default 200 per scene, gets the quick way in the line that announces it.
LONG_DEFAULT = 100
QUICK_PER_SCENE = 20


def _progress(console: Any) -> Any:
    """The bars of ``colman eval``: in a narrow terminal the description (the line above says it in full) and the bar
    shrink, while the count, the elapsed time and the ETA stay whole (down to about 50 columns)."""
    return fitting_progress(console, "{task.description}", transient=False)


def plan_line(label: str, episodes: Sequence[Any], scenes: Sequence[str], *, per_scene_default: bool) -> str:
    """'scoring LABEL on 1000 episodes (200 per scene x 5 scenes)', with the quick way when the default is long."""
    line = f"scoring {label} on {_count(episodes, scenes)}"
    if per_scene_default and len(episodes) > LONG_DEFAULT:
        quick = QUICK_PER_SCENE * len(scenes)
        line += f"; --episodes {QUICK_PER_SCENE} scores {quick} episodes for a quick look"
    return line


def _say_expected(console: Any, total: int) -> Any:
    """An ``on_episode`` that says, after the first :data:`EXPECT_AFTER` episodes, the time expected for all."""
    t0, done = time.perf_counter(), [0]

    def on_episode() -> None:
        done[0] += 1
        if done[0] == EXPECT_AFTER and total > EXPECT_AFTER:
            took = time.perf_counter() - t0
            console.print(f"expected: about {duration(took * total / done[0])} for all {total} ({done[0]} took "
                          f"{took:.1f} s)", highlight=False)  # fmt: skip

    return on_episode


def run_evaluation(settings: EvalSettings, *, console: Any = None, agent: Agent | None = None) -> dict[str, Any]:
    """Score ``settings.eval.agent`` on the fixed episodes; returns {"run_dir", "summary", "records", "seconds"}.
    ``agent``: that agent already built (a checkpoint's, from the one read of its file); by default it is made
    here, once, from its name."""
    if console is None:
        console = Console()
        if not console.is_terminal and not os.environ.get("COLUMNS"):  # logs and pipes: one line per table row
            console = Console(width=160)
    ev, sim, task = settings.eval, settings.sim, settings.task
    scenes = resolve_scenes(ev.only_scenes) if ev.only_scenes else split_scenes(ev.split)
    if ev.episodes_file is None and ev.default_episodes < 1:
        raise ConfigError("--episodes must be at least 1")
    # Check what can be checked before a run directory exists (bad input writes nothing).
    agent = agent if agent is not None else make_agent(ev.agent, settings)
    preloaded = None
    if ev.episodes_file is not None:
        preloaded = load_episodes(ev.episodes_file, sim, task, scenes if ev.only_scenes else None, ev.episodes)
        scenes = list(dict.fromkeys(e.scene for e in preloaded))
    label = ev.agent if ev.agent != "checkpoint" else f"checkpoint {ev.checkpoint}"
    env = FurnLiftEnv(sim, task, frames=agent.needs_frames)
    try:
        _ = env.task  # starts the backend: a simulator that cannot start fails here, before a run directory exists
        if preloaded is None:  # drawn (or read from the cache) before the run exists: a draw that fails writes nothing
            with _progress(console) as progress:
                total = ev.default_episodes * len(scenes)
                bar = progress.add_task("fixed episodes (generated once, then cached)", total=total)
                episodes, digests = fixed_episodes(
                    env.task, scenes, ev.default_episodes, cache_dir=ev.episodes_dir, base=ev.episode_seed,
                    on_generated=lambda: progress.advance(bar),
                )  # fmt: skip
                progress.update(bar, completed=total)
            scenes = [s for s in scenes if s in digests]  # a static scene without the target class is left out
            source = "generated"
        else:
            episodes, digests, source = preloaded, {}, str(ev.episodes_file)
        # named after what it scored (a checkpoint: its training run and episode), so --compare tells models apart
        scored = getattr(agent, "name", None)
        scored = re.sub(r"[^\w.+-]+", "-", scored if isinstance(scored, str) and scored else ev.agent)[:80]
        with open_run("eval", settings, name=_eval_name(settings.run, f"eval-{scored}-{ev.split}")) as run:
            with _progress(console) as progress:
                key = episode_key(sim, task, ev.episode_seed)
                write_episode_file(run.path("episodes.json"), key, digests, episodes)
                default = ev.episodes is None and ev.episodes_file is None
                console.print(plan_line(label, episodes, scenes, per_scene_default=default), highlight=False)
                bar = progress.add_task(f"eval {label}", total=len(episodes))
                expected = _say_expected(progress.console, len(episodes))
                recorder = make_recorder(settings.record, episodes, run.path("recordings"), console)
                t0 = time.perf_counter()
                records = evaluate(
                    ev.agent, episodes, sim, task, configs=settings, workers=ev.workers,
                    on_episode=lambda r: (progress.advance(bar), expected()), env=env if ev.workers <= 1 else None,
                    observer=recorder, agent=agent,
                )  # fmt: skip
                seconds = time.perf_counter() - t0
            if recorder is not None:  # --record N / --record-failures (docs/recordings.md)
                recorder.finish(records, console)
            return _report(run, console, records, seconds, label, ev, sim, task, scenes, source)
    finally:
        env.close()


def _eval_name(run: RunConfig, base: str) -> str:
    """--name, else ``base`` (eval-RUN-epN-split: what was scored), else base-2, base-3, ... (no time stamp: the
    scored training run has one already, and the name is what --compare shows)."""
    if run.name:
        return run.name
    root = Path(run.runs_dir or "runs")
    name, k = base, 1
    while (root / name).exists():
        k += 1
        name = f"{base}-{k}"
    return name


def _episodes(n: int) -> str:
    """'1 episode', '2 episodes'."""
    return f"{n} episode{'s' * (n != 1)}"


def _count(episodes: Sequence[Any], scenes: Sequence[str]) -> str:
    """'10 episodes (2 per scene x 5 scenes)': what --episodes counted, said with the total."""
    per = {}
    for e in episodes:
        s = e["scene"] if isinstance(e, dict) else e.scene
        per[s] = per.get(s, 0) + 1
    counts = set(per.values())
    n = len(episodes)
    if len(per) <= 1:
        return _episodes(n) + (f" ({next(iter(per))})" if per else "")
    if len(counts) == 1:
        return f"{n} episodes ({counts.pop()} per scene x {len(per)} scenes)"
    return f"{n} episodes ({min(counts)}-{max(counts)} per scene x {len(per)} scenes)"


def _report(run: Any, console: Any, records: list[dict[str, Any]], seconds: float, label: str, ev: EvalConfig,
            sim: SimConfig, task: TaskConfig, scenes: list[str], source: str) -> dict[str, Any]:  # fmt: skip
    """Write results.json / results.csv / episodes.jsonl, log eval/* and print the table."""
    summary = summarize(records)
    result = {
        "agent": label,
        "split": "file" if ev.episodes_file else ev.split if not ev.only_scenes else "custom",
        "scenes": scenes,
        "scene_type": task.scene_type,
        "backend": sim.backend,
        "episodes": len(records),
        "episode_source": source,
        "seconds": seconds,
        "summary": summary,
    }
    targets = list(dict.fromkeys(str(r.get("target", "Television")) for r in records))
    result["targets"] = targets
    result["target_split"] = task.target_split
    if len(targets) > 1:  # seen / unseen studies read success per class
        result["by_target"] = {t: summarize([r for r in records if r.get("target") == t])["all"] for t in targets}
    run.write_json("results.json", result)
    atomic_write_text(run.path("results.csv"), csv_text(summary))
    with atomic_open(run.path("episodes.jsonl"), "w") as fh:
        for r in records:
            fh.write(json.dumps(r) + "\n")
    run.log(0, {f"eval/{k}": v["mean"] for k, v in summary["all"].items() if k != "n"})
    title = (
        f"{label} on {result['split']} ({', '.join(scenes) if len(scenes) <= 3 else f'{len(scenes)} scenes'}, "
        f"{task.scene_type}, {_episodes(len(records))}, {sim.backend}) - mean ± 95% CI"
    )
    console.print(rich_table(summary, title, console.width))
    for t, entry in result.get("by_target", {}).items():
        console.print(f"  {t}: success {cell(entry, 'success')} ({_episodes(entry['n'])})")
    console.print(f"{_count(records, scenes)} in {seconds:.1f} s; results in {run.dir}")
    return {"run_dir": run.dir, "summary": summary, "records": records, "seconds": seconds}
