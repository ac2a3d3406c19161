"""FurnLift metrics as pure functions (as Cordial Sync's FurnLift episode ``info()`` codes them).

- success (the paper's "accuracy"): 1 if the TV was lifted;
- MD-SPL = S * (m + 1e-4) / (max(m, T / n) + 1e-4): m = mean over agents of the Manhattan distance from the
  agent's start to the TV centre in grid steps, T = agent-steps in total, n = number of agents;
- final distance: mean over agents of the Manhattan distance in metres from the agent to the TV centre at the end
  (Cordial Sync rounds it to 2 decimals per episode; colman keeps full precision);
- episode length: agent-steps in total (both agents; 500 at the cap);
- reward: the episode's return summed over both agents (Cordial Sync's ``total_reward``, the scale of the paper's
  Tables I/II); reward_per_agent: that sum divided by the number of agents;
- counters: missed / failed pickups (with causes), failed actions;
- joint-policy diagnostics for policies that expose a joint distribution: invalid probability mass and the L1
  distance to the rank-one product of the marginals (computed by :mod:`colman.policies.distributions`); SYNC's
  mixture weights (the mean largest weight, their sd over an episode's steps); a checkpoint's agreement with the
  expert's joint action (per step, and per agent-action) (:class:`colman.rl.episode_loop.JointDiagnostics`);
- means with a 95% confidence half-width 1.96 sd / sqrt(n) (population sd, as numpy's default in Cordial Sync's
  summary script) and difficulty bins by m: easy <= 10, medium 10 < m <= 17, hard > 17. (That script
  filters medium as 11 < m <= 17 and hard as m > 18, so fractional m in (10, 11] and (17, 18] fell in no bin;
  colman's bins have no gaps.)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

EPS = 1e-4
EASY_MAX = 10.0
MEDIUM_MAX = 17.0
BINS = ("all", "easy", "medium", "hard")

#: Metrics summarised per evaluation, in table order: (key, label, higher is better).
METRICS: tuple[tuple[str, str, bool], ...] = (
    ("md_spl", "MD-SPL", True),
    ("ep_length", "Ep len", False),
    ("final_distance", "Final dist", False),
    ("success", "Success", True),
    ("reward", "Reward", True),
    ("reward_per_agent", "Reward/agent", True),
    ("missed_pickups", "Missed pickups", False),
    ("failed_pickups", "Failed pickups", False),
    ("failed_pickups_distance", "Failed (dist)", False),
    ("failed_pickups_visibility", "Failed (vis)", False),
    ("failed_actions", "Failed actions", False),
)
#: Summarised too when every episode record has them (policies with a joint distribution).
OPTIONAL_METRICS: tuple[tuple[str, str, bool], ...] = (
    ("invalid_prob_mass", "Invalid mass", False),
    ("dist_to_low_rank", "Dist rank-1", False),
    ("mixture_max_weight", "Max mix weight", True),
    ("mixture_weight_sd", "Mix weight sd", True),
    ("expert_joint_agreement", "Expert joint", True),
    ("expert_agent_agreement", "Expert agent", True),
)


def manhattan_m(a: Sequence[float], b: Sequence[float]) -> float:
    """|dx| + |dz| in metres between two (x, z) points."""
    return abs(float(a[0]) - float(b[0])) + abs(float(a[1]) - float(b[1]))


def mean_manhattan_m(points: Sequence[Sequence[float]], target: Sequence[float]) -> float:
    """Mean over agents of the Manhattan distance in metres from each (x, z) point to the target (x, z)."""
    return sum(manhattan_m(p, target) for p in points) / len(points)


def initial_manhattan_steps(starts: Sequence[Sequence[float]], tv: Sequence[float], grid_size: float) -> float:
    """m of MD-SPL: mean over agents of the start-to-TV-centre Manhattan distance, in grid steps."""
    return mean_manhattan_m(starts, tv) / grid_size


def md_spl(success: bool | float, initial_steps: float, agent_steps: int, n_agents: int = 2) -> float:
    """MD-SPL of one episode (Cordial Sync's ``spl_manhattan``)."""
    m = float(initial_steps)
    return float(success) * (m + EPS) / (max(m, agent_steps / n_agents) + EPS)


def difficulty(initial_steps: float) -> str:
    """easy (m <= 10), medium (10 < m <= 17) or hard (m > 17)."""
    if initial_steps <= EASY_MAX:
        return "easy"
    if initial_steps <= MEDIUM_MAX:
        return "medium"
    return "hard"


def episode_metrics(
    *,
    success: bool,
    starts: Sequence[Sequence[float]],
    ends: Sequence[Sequence[float]],
    tv: Sequence[float],
    agent_steps: int,
    returns: Sequence[float],
    grid_size: float,
    counters: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """The per-episode record every summary is built from (positions are (x, z) in metres)."""
    m = initial_manhattan_steps(starts, tv, grid_size)
    n = len(starts)
    out: dict[str, Any] = {
        "success": float(bool(success)),
        "md_spl": md_spl(success, m, agent_steps, n),
        "ep_length": int(agent_steps),
        "final_distance": mean_manhattan_m(ends, tv),
        "reward": float(sum(returns)),  # Cordial Sync's total_reward: both agents' returns added
        "reward_per_agent": float(sum(returns)) / len(returns),
        "initial_manhattan_steps": m,
        "difficulty": difficulty(m),
    }
    out.update({k: int(v) for k, v in (counters or {}).items()})
    return out


def mean_ci(values: Iterable[float]) -> tuple[float, float]:
    """(mean, 95% half-width 1.96 sd / sqrt(n)) with the population sd; (nan, nan) for no values, and a nan
    half-width for one value (one episode says nothing of the spread: tables show its mean alone)."""
    v = np.asarray(list(values), dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), math.nan
    return float(v.mean()), float(1.96 * v.std() / math.sqrt(v.size))


def summarize(records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """{bin: {"n": count, metric: {"mean", "ci"}}} over all episodes and per difficulty bin."""
    keys = [k for k, _, _ in METRICS if all(k in r for r in records)]
    keys += [k for k, _, _ in OPTIONAL_METRICS if records and all(k in r for r in records)]
    out: dict[str, dict[str, Any]] = {}
    for b in BINS:
        rows = [r for r in records if b == "all" or r["difficulty"] == b]
        entry: dict[str, Any] = {"n": len(rows)}
        for k in keys:
            mean, ci = mean_ci(r[k] for r in rows)
            entry[k] = {"mean": mean, "ci": ci}
        out[b] = entry
    return out
