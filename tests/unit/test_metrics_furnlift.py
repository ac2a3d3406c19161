"""FurnLift metrics against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colman.evaluation.tables import cell
from colman.policies.distributions import dist_to_low_rank, invalid_prob_mass
from colman.tasks.metrics import (
    difficulty,
    episode_metrics,
    initial_manhattan_steps,
    md_spl,
    mean_ci,
    mean_manhattan_m,
    summarize,
)

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics


def _record(success: bool) -> dict:
    return episode_metrics(success=success, starts=[(0.0, 0.0), (1.0, 0.0)], ends=[(0.0, 0.0), (1.0, 0.0)],
                           tv=(0.0, 2.0), agent_steps=40, returns=[1.0, 1.0], grid_size=0.25)  # fmt: skip


def test_md_spl_by_hand():
    # m = 10 grid steps, 30 agent-steps by 2 agents: 10.0001 / (max(10, 15) + 0.0001)
    assert md_spl(True, 10.0, 30, 2) == pytest.approx(10.0001 / 15.0001)
    # faster than m per agent (T / n = 8 < m = 10): capped at 1
    assert md_spl(True, 10.0, 16, 2) == pytest.approx(1.0)
    assert md_spl(False, 10.0, 30, 2) == 0.0
    # m = 0 (start on the TV's cell): the 1e-4 terms keep it finite: 0.0001 / (2 + 0.0001)
    assert md_spl(True, 0.0, 4, 2) == pytest.approx(0.0001 / 2.0001)


def test_manhattan_distances_by_hand():
    tv = (1.0, 2.0)
    # agent A at (0, 0): 1 + 2 = 3 m; agent B at (1.5, 1.25): 0.5 + 0.75 = 1.25 m -> mean 2.125 m
    assert mean_manhattan_m([(0.0, 0.0), (1.5, 1.25)], tv) == pytest.approx(2.125)
    assert initial_manhattan_steps([(0.0, 0.0), (1.5, 1.25)], tv, 0.25) == pytest.approx(8.5)


def test_difficulty_bins_have_no_gaps():
    assert difficulty(10.0) == "easy"
    assert difficulty(10.5) == "medium"  # fell in no bin in Cordial Sync's summarize_furnlift_eval_results.py
    assert difficulty(17.0) == "medium"
    assert difficulty(17.25) == "hard"  # ditto
    assert difficulty(30) == "hard"


def test_mean_and_95_ci_by_hand():
    mean, ci = mean_ci([1, 0, 1, 0])  # population sd 0.5 -> 1.96 * 0.5 / 2
    assert mean == 0.5 and ci == pytest.approx(0.49)
    assert all(math.isnan(x) for x in mean_ci([]))


def test_one_value_has_no_interval_and_tables_show_its_mean_alone():
    """One episode says nothing of the spread: no half-width (it was 0.0, printed as a certain ±0.000)."""
    mean, ci = mean_ci([3.0])
    assert mean == 3.0 and math.isnan(ci)
    summary = summarize([_record(success=True)])
    assert cell(summary["all"], "success") == "1.000"
    two = summarize([_record(success=True), _record(success=False)])
    assert cell(two["all"], "success") == "0.500±0.693"  # population sd 0.5: 1.96 * 0.5 / sqrt(2)


def test_joint_policy_diagnostics_by_hand():
    # 2 actions, index 1 = Pickup: exactly-one-picks-up cells are (0, 1) and (1, 0)
    p = np.array([[0.4, 0.1], [0.2, 0.3]])
    assert invalid_prob_mass(p, 1) == pytest.approx(0.3)
    # marginals (0.5, 0.5) and (0.6, 0.4): product [[.3, .2], [.3, .2]] -> |.1| + |.1| + |.1| + |.1| = 0.4
    assert dist_to_low_rank(p) == pytest.approx(0.4)
    assert dist_to_low_rank(np.outer([0.2, 0.8], [0.5, 0.5])) == pytest.approx(0.0)


def test_episode_record_and_summary_by_hand():
    # success after 20 agent-steps: starts 2.0 m and 3.0 m from the TV -> m = 2.5 / 0.25 = 10 steps
    a = episode_metrics(
        success=True,
        starts=[(0.0, 0.0), (5.0, 0.0)],
        ends=[(1.0, 0.5), (2.5, 0.0)],
        tv=(2.0, 0.0),
        agent_steps=20,
        returns=[0.9, 0.9],
        grid_size=0.25,
        counters={"missed_pickups": 1},
    )
    assert a["initial_manhattan_steps"] == pytest.approx(10.0) and a["difficulty"] == "easy"
    assert a["md_spl"] == pytest.approx(1.0)  # T / n = 10 = m
    assert a["final_distance"] == pytest.approx((1.5 + 0.5) / 2)
    # reward: Cordial Sync's total_reward, the two agents' returns added; per agent: half of it
    assert a["reward"] == pytest.approx(1.8) and a["reward_per_agent"] == pytest.approx(0.9)
    assert a["missed_pickups"] == 1 and a["ep_length"] == 20
    b = episode_metrics(
        success=False,
        starts=[(0.0, 0.0), (0.0, 9.0)],
        ends=[(0.0, 0.0), (0.0, 9.0)],
        tv=(0.0, 4.5),
        agent_steps=500,
        returns=[-2.5, -3.5],
        grid_size=0.25,
        counters={"missed_pickups": 0},
    )
    assert b["difficulty"] == "hard" and b["md_spl"] == 0.0 and b["reward"] == pytest.approx(-6.0)
    assert b["reward_per_agent"] == pytest.approx(-3.0)
    s = summarize([a, b])
    assert s["all"]["n"] == 2 and s["easy"]["n"] == 1 and s["medium"]["n"] == 0 and s["hard"]["n"] == 1
    assert s["all"]["success"]["mean"] == 0.5 and s["all"]["success"]["ci"] == pytest.approx(1.96 * 0.5 / math.sqrt(2))
    assert s["all"]["ep_length"]["mean"] == 260.0
    assert s["easy"]["md_spl"]["mean"] == pytest.approx(1.0) and math.isnan(s["easy"]["md_spl"]["ci"])  # one episode
    assert math.isnan(s["medium"]["success"]["mean"])
    assert "invalid_prob_mass" not in s["all"]  # only when every record has it
