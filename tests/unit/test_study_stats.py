"""The study's paired tests against hand-computed values."""

from __future__ import annotations

import math

import pytest

from colman.study import stats


def test_binomial_two_sided_matches_hand_computed_tails():
    assert stats.binomial_two_sided(0, 5) == pytest.approx(2 / 32)  # 2 * P(X = 0), X ~ Bin(5, 1/2)
    assert stats.binomial_two_sided(5, 5) == pytest.approx(2 / 32)  # symmetric
    assert stats.binomial_two_sided(1, 6) == pytest.approx(2 * (1 + 6) / 64)
    assert stats.binomial_two_sided(3, 6) == 1.0  # 2 * 42/64 > 1: capped
    assert stats.binomial_two_sided(0, 0) == 1.0  # nothing to test
    with pytest.raises(ValueError):
        stats.binomial_two_sided(4, 3)


def test_mcnemar_counts_only_the_discordant_pairs():
    a = [1, 1, 1, 1, 1, 0, 1, 0]
    b = [0, 0, 0, 0, 0, 0, 1, 1]
    got = stats.mcnemar_exact(a, b)
    assert (got["a_only"], got["b_only"]) == (5, 1)
    assert got["p"] == pytest.approx(14 / 64)  # 2 * P(X <= 1), X ~ Bin(6, 1/2)
    got = stats.mcnemar_exact([1] * 6 + [0] * 4, [0] * 6 + [0] * 4)  # 6 to 0: 2/64, significant at 0.05
    assert got["p"] == pytest.approx(2 / 64) and got["p"] < stats.ALPHA
    assert stats.mcnemar_exact([1, 0], [1, 0])["p"] == 1.0  # no discordant pair
    with pytest.raises(ValueError):
        stats.mcnemar_exact([1], [1, 0])


def test_sign_test_leaves_ties_out():
    got = stats.sign_test([0.5, 0.2, 0.0, 0.3], [0.1, 0.2, 0.4, 0.0])
    assert (got["a_higher"], got["b_higher"], got["ties"]) == (2, 1, 1)
    assert got["p"] == 1.0  # 2 * P(X <= 1), X ~ Bin(3, 1/2) = 2 * 4/8
    got = stats.sign_test([1.0] * 7 + [0.0] * 3, [0.0] * 10)
    assert (got["a_higher"], got["b_higher"], got["ties"]) == (7, 0, 3)
    assert got["p"] == pytest.approx(2 / 128)


def test_paired_bootstrap_interval():
    mean, lo, hi = stats.paired_bootstrap_ci([0.5, 0.7, 0.9], [0.3, 0.5, 0.7])
    assert (mean, lo, hi) == pytest.approx((0.2, 0.2, 0.2))  # a constant difference has no spread
    a = [0.0, 1.0, 0.5, 0.25, 0.75, 1.0, 0.0, 0.5]
    b = [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    mean, lo, hi = stats.paired_bootstrap_ci(a, b, seed=3)
    assert mean == pytest.approx(sum(a) / 8 - 0.5)
    assert lo < mean < hi and -0.5 <= lo and hi <= 0.5  # inside the range of the differences
    assert stats.paired_bootstrap_ci(a, b, seed=3) == (mean, lo, hi)  # seeded: reproducible
    assert stats.paired_bootstrap_ci([], [])[0] != stats.paired_bootstrap_ci([], [])[0]  # nan for no episodes


def test_interval_overlap():
    assert not stats.intervals_overlap(0.5, 0.1, 0.75, 0.1)  # [0.4, 0.6] and [0.65, 0.85]
    assert stats.intervals_overlap(0.5, 0.1, 0.65, 0.05)  # they touch at 0.6
    assert stats.intervals_overlap(0.75, 0.1, 0.5, 0.2)  # order does not matter
    # a mean of one episode has no CI (NaN): not "do not overlap", which the comparison used to read it as
    assert stats.intervals_overlap(0.5, math.nan, 0.5, 0.1) is None
    assert stats.intervals_overlap(0.0, 0.1, 1.0, math.nan) is None


def test_a_single_episode_comparison_says_its_cis_are_not_known():
    from colman.study.report import compare
    from colman.study.report_targets import target_split_comparisons, targets_markdown

    one = {("FloorPlan221", 0): {"success": 1.0, "md_spl": 0.5}}
    other = {("FloorPlan221", 0): {"success": 0.0, "md_spl": 0.0}}
    statement = compare("a", one, "b", other, "val")["statement"]
    assert "95% CIs not known (a single episode)" in statement and "do not overlap" not in statement
    # seen vs unseen within a run: a slot of one episode (its CI null in report.json) shows no "± 0"
    slot = {"episodes": 1, "success": {"mean": 1.0, "ci": None}, "md_spl": {"mean": 0.5, "ci": None}}
    many = {"episodes": 40, "success": {"mean": 0.25, "ci": 0.14}, "md_spl": {"mean": 0.1, "ci": 0.05}}
    data = {"slots": [{"targets": "seen"}, {"targets": "unseen"}], "splits": ["val"], "baselines": [],
            "runs": [{"name": "r", "eval": {"val-seen": slot, "val-unseen": many}}]}  # fmt: skip
    (c,) = target_split_comparisons(data)
    assert c["ci_overlap"] is None and "95% CIs not known (a single episode)" in c["statement"]
    assert "1.000 (1 of 1)" in c["statement"] and "0.250 ± 0.14 (10 of 40)" in c["statement"]
    table = "\n".join(targets_markdown({**data, "target_splits": [c]}))
    assert "| r | 1.000 | 0.250 ± 0.14 | 0.500 | 0.100 ± 0.05 |" in table


def test_fisher_exact_matches_hand_computed_hypergeometric_sums():
    # 3/4 vs 1/4: tables x = 0..4 have C(4,x) C(4,4-x) / 70 = 1, 16, 36, 16, 1 (/70); x = 3 is 16/70
    assert stats.fisher_exact(3, 4, 1, 4) == pytest.approx(34 / 70)
    assert stats.fisher_exact(1, 4, 3, 4) == pytest.approx(34 / 70)  # symmetric
    # 5/5 vs 0/5: C(5,x) C(5,5-x) / 252 = 1, 25, 100, 100, 25, 1; only the two extreme tables count
    assert stats.fisher_exact(5, 5, 0, 5) == pytest.approx(2 / 252) and stats.fisher_exact(5, 5, 0, 5) < stats.ALPHA
    # 2/2 vs 0/3 (unequal sizes): x = 0, 1, 2 have 3, 6, 1 (/10); only x = 2 is as unlikely
    assert stats.fisher_exact(2, 2, 0, 3) == pytest.approx(1 / 10)
    assert stats.fisher_exact(0, 4, 0, 6) == 1.0 and stats.fisher_exact(0, 0, 1, 3) == 1.0  # nothing to test
    with pytest.raises(ValueError):
        stats.fisher_exact(3, 2, 0, 1)
