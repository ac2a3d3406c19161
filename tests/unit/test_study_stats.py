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


def _t_tail_by_integration(t: float, df: int, steps: int = 20_000) -> float:
    """2 P(T >= t) by the midpoint rule on Student's t density over [t, inf), mapped onto [0, 1) by x = t + v / (1 -
    v) (a computation independent of the incomplete beta function the module uses)."""
    const = math.gamma((df + 1) / 2) / (math.sqrt(df * math.pi) * math.gamma(df / 2))
    h, area = 1.0 / steps, 0.0
    for i in range(steps):
        v = (i + 0.5) * h
        x = t + v / (1 - v)
        area += const * (1 + x * x / df) ** (-(df + 1) / 2) / (1 - v) ** 2 * h
    return 2 * area


def test_t_distribution_against_tables_and_its_density():
    # the two-sided 95% critical values of Student's t printed in every statistics table
    for df, critical in ((1, 12.706), (2, 4.303), (3, 3.182), (4, 2.776), (10, 2.228), (30, 2.042)):
        assert stats.t_quantile(df) == pytest.approx(critical, abs=5e-4)
    assert stats.t_quantile(100_000) == pytest.approx(1.960, abs=5e-4)  # the normal's 1.96 in the limit
    for t, df in ((1.0, 3), (2.5, 4), (3.674, 4), (0.3, 7)):
        assert stats.t_two_sided_p(t, df) == pytest.approx(_t_tail_by_integration(t, df), rel=1e-4, abs=1e-6)
    assert stats.t_two_sided_p(0.0, 5) == pytest.approx(1.0)
    assert stats.incomplete_beta(2.0, 3.0, 0.4) == pytest.approx(0.5248)  # 1 - sum_{k<2} C(4,k) .4^k .6^(4-k)


def test_seed_interval_is_t_over_sample_sd():
    mean, half = stats.seed_interval([0.5, 0.6, 0.7])
    assert mean == pytest.approx(0.6)
    assert half == pytest.approx(4.302653 * 0.1 / math.sqrt(3), rel=1e-6)  # s = 0.1 (n - 1 in the sd), t_2
    mean, half = stats.seed_interval([0.4])
    assert mean == 0.4 and math.isnan(half)  # one seed: no spread known
    assert all(math.isnan(x) for x in stats.seed_interval([]))


def test_welch_t_test_matches_a_hand_computed_case():
    got = stats.welch_t_test([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    # means 2 and 5, sample variances 1 and 1: se = sqrt(1/3 + 1/3); df = (2/3)^2 / (2 (1/3)^2 / 2) = 4
    assert got["diff"] == pytest.approx(-3.0)
    assert got["t"] == pytest.approx(-3.0 / math.sqrt(2 / 3))
    assert got["df"] == pytest.approx(4.0)
    assert got["p"] == pytest.approx(0.0213116, rel=1e-4)  # 2 P(T_4 >= 3.6742)
    assert got["ci"] == pytest.approx([-3.0 - 2.776445 * math.sqrt(2 / 3), -3.0 + 2.776445 * math.sqrt(2 / 3)])
    # unequal variances and sizes: Welch-Satterthwaite degrees of freedom below na + nb - 2
    got = stats.welch_t_test([0.1, 0.9, 0.5, 0.3], [0.4, 0.45])
    va, vb = (sum((x - 0.45) ** 2 for x in [0.1, 0.9, 0.5, 0.3]) / 3) / 4, (2 * 0.025**2) / 2
    assert got["df"] == pytest.approx((va + vb) ** 2 / (va**2 / 3 + vb**2 / 1))
    assert got["df"] < 4
    assert math.isnan(stats.welch_t_test([0.5], [0.2, 0.3])["p"])  # one seed: no test
    assert stats.welch_t_test([0.5, 0.5], [0.5, 0.5])["p"] == 1.0  # no spread, no difference
