"""Paired comparisons of two policies scored on the same fixed episodes (pure functions).

Two runs evaluated on the same fixed val/test episodes give paired outcomes, so the tests here use the pairing
(each episode is its own control) instead of comparing two independent means:

- success (0/1): McNemar's exact test, a two-sided binomial test on the discordant pairs;
- MD-SPL (continuous, many ties at 0): the two-sided exact sign test on the non-zero differences, and a paired
  bootstrap 95% interval of the mean difference (percentile method, seeded: the same inputs give the same interval);
- the 95% intervals of the two means (1.96 sd / sqrt(n), as the evaluation tables print): overlap or not.

One test is unpaired: a policy's success on the seen and on the unseen target classes comes from two different
fixed episode sets, so those two are compared with Fisher's exact test on the 2x2 table of successes and failures.

Across training seeds (a study with ``seeds``), each seed's mean over the fixed episodes is one sample of what the
configuration learns: :func:`seed_interval` is the 95% interval of their mean (Student's t with n - 1 degrees of
freedom, as a handful of seeds needs), and :func:`welch_t_test` compares two configurations' per-seed means
without assuming equal variances (Welch's t-test, as Henderson et al. (2018), "Deep Reinforcement Learning that
Matters", recommend for RL results over seeds).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

#: The significance level the study report uses.
ALPHA = 0.05


def binomial_two_sided(k: int, n: int) -> float:
    """Exact two-sided p-value of k successes in n fair coin flips: 2 P(X <= min(k, n-k)), capped at 1."""
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 1.0
    m = min(k, n - k)
    tail = sum(math.comb(n, i) for i in range(m + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def mcnemar_exact(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """McNemar's exact test on paired 0/1 outcomes.

    Returns {"a_only": episodes where only A succeeded, "b_only": only B, "p": two-sided p-value}.
    """
    _same_length(a, b)
    a_only = sum(1 for x, y in zip(a, b, strict=True) if x >= 0.5 > y)
    b_only = sum(1 for x, y in zip(a, b, strict=True) if y >= 0.5 > x)
    return {"a_only": a_only, "b_only": b_only, "p": binomial_two_sided(a_only, a_only + b_only)}


def sign_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Exact two-sided sign test of paired values: {"a_higher", "b_higher", "ties", "p"}; ties are left out."""
    _same_length(a, b)
    higher = sum(1 for x, y in zip(a, b, strict=True) if x > y)
    lower = sum(1 for x, y in zip(a, b, strict=True) if x < y)
    return {"a_higher": higher, "b_higher": lower, "ties": len(a) - higher - lower,
            "p": binomial_two_sided(higher, higher + lower)}  # fmt: skip


def paired_bootstrap_ci(
    a: Sequence[float], b: Sequence[float], *, resamples: int = 2000, seed: int = 0, level: float = 0.95
) -> tuple[float, float, float]:
    """(mean of a - b, lower, upper): percentile bootstrap interval of the mean paired difference.

    Episodes are resampled with replacement (the pairs stay together); ``seed`` makes the interval reproducible.
    """
    _same_length(a, b)
    d = [x - y for x, y in zip(a, b, strict=True)]
    if not d:
        return (math.nan, math.nan, math.nan)
    rng = random.Random(seed)
    n = len(d)
    means = sorted(sum(d[rng.randrange(n)] for _ in range(n)) / n for _ in range(resamples))
    lo = means[int(math.floor((1 - level) / 2 * (resamples - 1)))]
    hi = means[int(math.ceil((1 + level) / 2 * (resamples - 1)))]
    return (sum(d) / n, lo, hi)


def intervals_overlap(mean_a: float, ci_a: float, mean_b: float, ci_b: float) -> bool | None:
    """Whether [mean_a - ci_a, mean_a + ci_a] and [mean_b - ci_b, mean_b + ci_b] share a point; None where a CI is
    not known (NaN: a mean of one episode), which neither overlaps nor does not."""
    if math.isnan(ci_a) or math.isnan(ci_b):
        return None
    return mean_a - ci_a <= mean_b + ci_b and mean_b - ci_b <= mean_a + ci_a


def fisher_exact(success_a: int, n_a: int, success_b: int, n_b: int) -> float:
    """Two-sided p-value of Fisher's exact test: ``success_a`` of ``n_a`` vs ``success_b`` of ``n_b`` (independent
    samples). The p-value sums the hypergeometric probabilities of every table with the same margins that is no
    more likely than the observed one (the usual two-sided definition; a relative tolerance of 1e-7 keeps tables
    as likely as the observed one, up to rounding, in the sum)."""
    if not (0 <= success_a <= n_a and 0 <= success_b <= n_b):
        raise ValueError(f"need 0 <= successes <= n, got {success_a}/{n_a} and {success_b}/{n_b}")
    k, n = success_a + success_b, n_a + n_b
    if n_a == 0 or n_b == 0 or k in (0, n):
        return 1.0
    total = math.comb(n, k)
    probs = {x: math.comb(n_a, x) * math.comb(n_b, k - x) / total for x in range(max(0, k - n_b), min(k, n_a) + 1)}
    observed = probs[success_a]
    return min(1.0, sum(p for p in probs.values() if p <= observed * (1 + 1e-7)))


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of the regularised incomplete beta function (modified Lentz's method)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 500):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((qam + m2) * (a + m2)), -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def incomplete_beta(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b), for a, b > 0 and 0 <= x <= 1."""
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"need 0 <= x <= 1, got {x}")
    if x in (0.0, 1.0):
        return x
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    # the fraction converges fast below (a + 1) / (a + b + 2); above it, the symmetry I_x(a, b) = 1 - I_1-x(b, a)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _beta_fraction(a, b, x) / a
    return 1.0 - math.exp(log_front) * _beta_fraction(b, a, 1.0 - x) / b


def t_two_sided_p(t: float, df: float) -> float:
    """P(|T| >= |t|) for Student's t with ``df`` degrees of freedom: I_{df/(df+t^2)}(df/2, 1/2)."""
    if df <= 0 or math.isnan(t):
        return math.nan
    return incomplete_beta(df / 2.0, 0.5, df / (df + t * t))


def t_quantile(df: float, level: float = 0.95) -> float:
    """The two-sided ``level`` critical value of Student's t (4.303 for df 2 at 95%), by bisection on the tail."""
    if df <= 0:
        return math.nan
    lo, hi = 0.0, 1.0
    while t_two_sided_p(hi, df) > 1.0 - level:
        hi *= 2.0
    for _ in range(200):
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if t_two_sided_p(mid, df) > 1.0 - level else (lo, mid)
    return (lo + hi) / 2.0


def seed_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """(mean, half-width of its ``level`` interval over seeds: t_{n-1} s / sqrt(n), s the sample sd); the
    half-width is NaN for one seed (a single seed says nothing of the spread between seeds)."""
    n = len(values)
    if n == 0:
        return math.nan, math.nan
    mean = sum(values) / n
    if n == 1:
        return mean, math.nan
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, t_quantile(n - 1, level) * sd / math.sqrt(n)


def welch_t_test(a: Sequence[float], b: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """Welch's t-test of two independent samples (per-seed means): {"diff": mean a - mean b, "t", "df"
    (Welch-Satterthwaite), "p" (two-sided), "ci": [lower, upper] of the difference}. NaN where a sample has fewer
    than two values; with no spread in either sample, p is 0 for a non-zero difference and 1 for none."""
    na, nb = len(a), len(b)
    nan = {"diff": math.nan, "t": math.nan, "df": math.nan, "p": math.nan, "ci": [math.nan, math.nan]}
    if na < 2 or nb < 2:
        return nan | ({"diff": sum(a) / na - sum(b) / nb} if na and nb else {})
    ma, mb = sum(a) / na, sum(b) / nb
    va = sum((x - ma) ** 2 for x in a) / (na - 1) / na
    vb = sum((x - mb) ** 2 for x in b) / (nb - 1) / nb
    diff, se = ma - mb, math.sqrt(va + vb)
    if se == 0.0:
        return {"diff": diff, "t": math.copysign(math.inf, diff) if diff else 0.0, "df": math.nan,
                "p": 0.0 if diff else 1.0, "ci": [diff, diff]}  # fmt: skip
    df = (va + vb) ** 2 / (va**2 / (na - 1) + vb**2 / (nb - 1))
    half = t_quantile(df, level) * se
    return {"diff": diff, "t": diff / se, "df": df, "p": t_two_sided_p(diff / se, df), "ci": [diff - half, diff + half]}


def _same_length(a: Sequence[float], b: Sequence[float]) -> None:
    if len(a) != len(b):
        raise ValueError(f"paired samples need the same length, got {len(a)} and {len(b)}")
