"""FurnLift step rules on hand-made situations: one test per reward / counter rule."""

from __future__ import annotations

import pytest

from colman.tasks.rules import ACTION_SETS, EpisodeCounters, RewardRules, judge_step, pickup_conditions

FAR = [(0, 0), (5, 3)]  # 8 grid steps apart: far enough
NEAR = [(0, 0), (4, 3)]  # 7 steps: too close


def test_success_needs_visibility_distance_and_both_pickups_and_pays_plus_one():
    cond = pickup_conditions([True, True], FAR, 8)
    out = judge_step(["Pickup", "Pickup"], cond, [None, None])
    assert out.lifted and out.rewards == (1.0, 1.0) and out.action_success == (True, True)
    assert out.missed_pickup == 0 and out.failed_pickups == (0, 0) and out.failed_actions == (0, 0)


def test_step_penalty_on_an_ordinary_step():
    cond = pickup_conditions([False, False], FAR, 8)
    out = judge_step(["MoveAhead", "RotateLeft"], cond, [True, True])
    assert not out.lifted and out.rewards == pytest.approx((-0.01, -0.01))
    assert out.failed_actions == (0, 0) and out.missed_pickup == 0


def test_failed_move_costs_the_failed_action_penalty():
    cond = pickup_conditions([False, True], FAR, 8)
    out = judge_step(["MoveAhead", "Pass"], cond, [False, True])
    assert out.rewards == pytest.approx((-0.03, -0.01))
    assert out.failed_actions == (1, 0) and out.failed_moves == (1, 0) and out.failed_pickups == (0, 0)


def test_failed_pickup_too_close_counts_distance_and_costs_013():
    cond = pickup_conditions([True, True], NEAR, 8)
    out = judge_step(["Pickup", "Pickup"], cond, [None, None])
    assert not out.lifted and out.rewards == pytest.approx((-0.13, -0.13))
    assert out.failed_pickups == (1, 1) and out.failed_pickups_distance == (1, 1)
    assert out.failed_pickups_visibility == (0, 0) and out.failed_actions == (1, 1) and out.failed_moves == (0, 0)
    assert out.missed_pickup == 0  # the conditions did not hold


def test_failed_pickup_not_visible_counts_visibility():
    cond = pickup_conditions([True, False], FAR, 8)
    out = judge_step(["Pickup", "MoveAhead"], cond, [None, True])
    assert out.failed_pickups == (1, 0) and out.failed_pickups_visibility == (1, 0)
    assert out.failed_pickups_distance == (0, 0)
    assert out.rewards == pytest.approx((-0.13, -0.01))


def test_missed_pickup_when_conditions_hold_but_one_agent_does_not_pick_up():
    cond = pickup_conditions([True, True], FAR, 8)
    out = judge_step(["Pickup", "RotateRight"], cond, [None, True])
    assert not out.lifted and out.missed_pickup == 1
    # the lone Pickup still fails (it never runs) but has neither cause
    assert out.failed_pickups == (1, 0) and out.failed_pickups_distance == (0, 0)
    assert out.failed_pickups_visibility == (0, 0)
    assert out.rewards == pytest.approx((-0.13, -0.01))


def test_min_distance_and_pickup_conditions():
    assert pickup_conditions([True, True], FAR, 8).far_enough
    assert not pickup_conditions([True, True], NEAR, 8).far_enough
    assert pickup_conditions([True, True], NEAR, 7).hold
    assert not pickup_conditions([True, False], FAR, 8).hold


def test_reward_rules_are_configurable():
    rules = RewardRules(success_reward=2.0, step_penalty=0.0, failed_action_penalty=-0.5, failed_pickup_penalty=0.0)
    cond = pickup_conditions([True, True], NEAR, 8)
    assert judge_step(["Pickup", "Pass"], cond, [None, True], rules).rewards == pytest.approx((-0.5, 0.0))


def test_counters_accumulate_agent_steps_and_returns():
    c = EpisodeCounters()
    c.add(judge_step(["Pickup", "Pickup"], pickup_conditions([True, True], NEAR, 8), [None, None]))
    c.add(judge_step(["MoveAhead", "Pickup"], pickup_conditions([True, True], FAR, 8), [False, None]))
    c.add(judge_step(["Pickup", "Pickup"], pickup_conditions([True, True], FAR, 8), [None, None]))
    assert c.agent_steps == 6 and c.lifted
    assert c.missed_pickups == 1 and c.failed_pickups == 3 and c.failed_pickups_distance == 2
    assert c.failed_actions == 4 and c.failed_moves == 1
    assert c.returns == pytest.approx([-0.13 - 0.03 + 1.0, -0.13 - 0.13 + 1.0])


def test_action_sets_share_their_first_five_actions():
    assert ACTION_SETS["code"] == ("MoveAhead", "RotateLeft", "RotateRight", "Pass", "Pickup")
    assert ACTION_SETS["paper"][:5] == ACTION_SETS["code"] and len(ACTION_SETS["paper"]) == 7
