"""bench/learn.py's statistics and figure: success curves over seeds against minutes and against episodes.

A seed's success at a minute (or an episode count) is that of its last scored checkpoint written by then (a step
function: what a user stopping the run then would have); before its first checkpoint the seed has no value. Across
seeds: the mean and the 95% half-width over seeds, Student's t with k - 1 degrees of freedom times the sample sd over
sqrt(k) (colman.study.stats.seed_interval, as a study's report: 4.30 s / sqrt(3) for 3 seeds); with one seed, the
half-width of its episodes' successes instead (colman.tasks.metrics.mean_ci).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from colman.study.stats import seed_interval
from colman.tasks.metrics import mean_ci

MARKS = 8  # points of each reported curve


def _at(points: list[dict[str, Any]], key: str, x: float) -> dict[str, Any] | None:
    """The last point with ``point[key] <= x`` (points sorted by ``key``), or None."""
    best = None
    for p in points:
        if p[key] <= x + 1e-9:
            best = p
    return best


def _across(by_seed: dict[int, list[dict[str, Any]]], key: str, x: float) -> dict[str, Any]:
    got = {s: _at(pts, key, x) for s, pts in by_seed.items()}
    have = {s: p for s, p in got.items() if p is not None}
    values = [p["success"] for p in have.values()]
    if not values:
        return {"at": x, "mean": float("nan"), "ci": float("nan"), "per_seed": {}, "seeds": 0}
    if len(values) == 1:
        mean, ci = mean_ci(next(iter(have.values()))["wins"])
    else:
        mean, ci = seed_interval(values)
    return {
        "at": x,
        "mean": mean,
        "ci": ci,
        "per_seed": {s: p["success"] for s, p in have.items()},
        "seeds": len(values),
    }


def aggregate(curves: dict[str, list[dict[str, Any]]], budget: float) -> dict[str, Any]:
    """{config: {minutes: [...], episodes: [...], final, updates_per_episode, seeds, points}} from the scored
    checkpoints of every run (``{seed, minutes, episodes, updates, success, n, wins}`` each)."""
    out: dict[str, Any] = {}
    for name, points in curves.items():
        by_seed: dict[int, list[dict[str, Any]]] = {}
        for p in sorted(points, key=lambda p: p["minutes"]):
            by_seed.setdefault(int(p["seed"]), []).append(p)
        if not by_seed:
            out[name] = {"seeds": 0, "minutes": [], "episodes": [], "final": {"mean": float("nan"), "ci": float("nan")},
                         "updates_per_episode": float("nan"), "points": []}  # fmt: skip
            continue
        most = max(p["episodes"] for p in points)
        span = max(budget, max(p["minutes"] for p in points))  # the last checkpoint, written on the stop, counts
        last = {s: pts[-1] for s, pts in by_seed.items()}
        finals = [p["success"] for p in last.values()]
        final_mean, final_ci = mean_ci(next(iter(last.values()))["wins"]) if len(finals) == 1 else seed_interval(finals)
        upe = [p["updates"] / p["episodes"] for p in last.values() if p["episodes"]]
        out[name] = {
            "seeds": len(by_seed),
            "minutes": [_across(by_seed, "minutes", span * k / MARKS) for k in range(1, MARKS + 1)],
            "episodes": [_across(_by_episodes(by_seed), "episodes", most * k / MARKS) for k in range(1, MARKS + 1)],
            "final": {
                "mean": final_mean,
                "ci": final_ci,
                "per_seed": {s: p["success"] for s, p in last.items()},
                "episodes": {s: p["episodes"] for s, p in last.items()},
                "minutes": {s: p["minutes"] for s, p in last.items()},
            },  # fmt: skip
            "updates_per_episode": sum(upe) / len(upe) if upe else float("nan"),
            "points": [{k: v for k, v in p.items() if k != "wins"} for p in points],
        }
    return out


def _by_episodes(by_seed: dict[int, list[dict[str, Any]]]) -> dict[int, list[dict[str, Any]]]:
    return {s: sorted(pts, key=lambda p: p["episodes"]) for s, pts in by_seed.items()}


def _mean_at(report: dict[str, Any], x: float) -> float:
    points = report["points"]
    by_seed: dict[int, list[dict[str, Any]]] = {}
    for p in sorted(points, key=lambda p: p["minutes"]):
        by_seed.setdefault(int(p["seed"]), []).append(p)
    got = [q["success"] for q in (_at(pts, "minutes", x) for pts in by_seed.values()) if q is not None]
    return sum(got) / len(got) if len(got) == len(by_seed) and got else float("nan")


def success_at(report: dict[str, Any], minutes: float) -> float:
    """The mean over seeds of the success at ``minutes`` (NaN while a seed has no checkpoint yet)."""
    return _mean_at(report, minutes)


def interval_at(report: dict[str, Any], minutes: float) -> tuple[float, float]:
    """(mean, 95% half-width) of the success at ``minutes``: over seeds (Student's t), or with one seed over its
    scored episodes (1.96 sqrt(p (1 - p) / n), as colman.tasks.metrics.mean_ci gives for 0/1 outcomes)."""
    by_seed: dict[int, list[dict[str, Any]]] = {}
    for p in sorted(report["points"], key=lambda p: p["minutes"]):
        by_seed.setdefault(int(p["seed"]), []).append(p)
    got = [q for q in (_at(pts, "minutes", minutes) for pts in by_seed.values()) if q is not None]
    if len(got) != len(by_seed) or not got:
        return float("nan"), float("nan")
    if len(got) == 1:
        p, n = got[0]["success"], got[0]["n"]
        return p, 1.96 * math.sqrt(p * (1 - p) / n) if n > 1 else float("nan")
    return seed_interval([q["success"] for q in got])


def level_minutes(report: dict[str, Any], level: float) -> float | None:
    """The first minute at which the mean over seeds reaches ``level``, or None if it never does."""
    if not report.get("points") or not math.isfinite(level):
        return None
    for t in sorted({p["minutes"] for p in report["points"]}):
        m = _mean_at(report, t)
        if math.isfinite(m) and m >= level - 1e-12:
            return t
    return None


def figure(report: dict[str, Any], path: Path, title: str) -> Path:
    """Two panels, success against minutes and against episodes: the mean over seeds with its interval, and each
    seed's scored checkpoints as faint points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for k, (name, r) in enumerate(report.items()):
        colour = f"C{k}"
        for ax, key, label in (
            (axes[0], "minutes", "minutes of wall-clock"),
            (axes[1], "episodes", "training episodes"),
        ):
            rows = [row for row in r[key] if math.isfinite(row["mean"])]
            xs = [row["at"] for row in rows]
            ys = [row["mean"] for row in rows]
            ci = [row["ci"] if math.isfinite(row["ci"]) else 0.0 for row in rows]
            ax.plot(
                xs, ys, color=colour, marker="o", label=f"{name} ({r['seeds']} seed{'s' if r['seeds'] != 1 else ''})"
            )
            ax.fill_between(
                xs,
                [max(0.0, y - c) for y, c in zip(ys, ci, strict=True)],  # a success rate stays in [0, 1]
                [min(1.0, y + c) for y, c in zip(ys, ci, strict=True)],
                color=colour,
                alpha=0.15,
            )
            ax.scatter(
                [p[key] for p in r["points"]], [p["success"] for p in r["points"]], color=colour, s=8, alpha=0.35
            )
            ax.set_xlabel(label)
    axes[0].set_ylabel("validation success")
    axes[0].set_ylim(0, 1)
    axes[0].legend(loc="upper left", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
