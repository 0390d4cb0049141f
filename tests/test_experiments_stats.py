"""The study's statistics against values worked out by hand (experiments/stats.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.stats import (
    bootstrap_ci,
    gini,
    gini_policing_index,
    lorenz,
    paired_t,
    retention,
)


def test_paired_t_matches_the_hand_computed_test() -> None:
    """Differences .5, −.5, 1, 1, .5: mean .5, SD √.375, SE √.375/√5 = .27386."""
    a, b = [1, 2, 3, 4, 5], [0.5, 2.5, 2, 3, 4.5]
    r = paired_t(a, b)
    se = math.sqrt(0.375) / math.sqrt(5)
    assert (r.n, r.df) == (5, 4)
    assert r.t == pytest.approx(0.5 / se, rel=1e-12)  # 1.8257
    assert r.p == pytest.approx(0.141927, abs=1e-6)  # two-sided P(|t(4)| > 1.8257)
    assert r.mean_diff == pytest.approx(0.5)
    assert r.ci == pytest.approx((0.5 - 2.776445 * se, 0.5 + 2.776445 * se), rel=1e-6)
    assert r.d_z == pytest.approx(0.5 / math.sqrt(0.375))  # 0.8165
    assert r.line().startswith("t(4) = 1.83, p = 0.14")
    swapped = paired_t(b, a)
    assert (swapped.t, swapped.mean_diff) == (pytest.approx(-r.t), pytest.approx(-0.5))


def test_paired_t_of_a_constant_difference_is_certain() -> None:
    assert paired_t([3, 4, 5], [1, 2, 3]).p == 0.0 and paired_t([3, 4, 5], [1, 2, 3]).t == math.inf
    same = paired_t([3, 4, 5], [3, 4, 5])
    assert (same.t, same.p, same.ci) == (0.0, 1.0, (0.0, 0.0))
    with pytest.raises(ValueError, match="two equal-length series"):
        paired_t([1, 2], [1, 2, 3])


def test_bootstrap_is_seeded_and_as_wide_as_the_normal_ci() -> None:
    x = np.random.default_rng(7).normal(10.0, 2.0, size=400)
    mean, lo, hi = bootstrap_ci(x, seed=3)
    assert bootstrap_ci(x, seed=3) == (mean, lo, hi)  # the same seed, the same CI
    assert bootstrap_ci(x, seed=4) != (mean, lo, hi)
    assert lo < mean < hi and mean == pytest.approx(x.mean())
    normal = 1.959964 * x.std(ddof=1) / math.sqrt(x.size)
    assert (hi - lo) / 2 == pytest.approx(normal, rel=0.1)


def test_retention_with_a_known_answer_and_the_naive_ratio_misleading() -> None:
    """Random −10, native −2, transferred −6: half the native margin is kept (0.5), while
    the naive ratio says the transferred agent is three times as good (3.0)."""
    shifts = 4
    r = retention(np.full((3, shifts), -6.0), np.full((2, shifts), -2.0), np.full(shifts, -10.0))
    assert r.retention == pytest.approx(0.5) and r.ci == pytest.approx((0.5, 0.5))
    assert r.naive == pytest.approx(3.0)
    assert (r.r_transfer, r.r_native, r.r_random) == (-6.0, -2.0, -10.0)
    rng = np.random.default_rng(0)
    t, n, rnd = rng.normal(6, 1, (5, 10)), rng.normal(10, 1, (5, 10)), rng.normal(2, 1, 10)
    noisy = retention(t, n, rnd, seed=1)
    assert noisy.ci[0] < noisy.retention < noisy.ci[1]
    assert retention(t, n, rnd, seed=1) == noisy  # seeded
    # seeds that agree and shifts that differ: the CI's width is the shifts' resampling
    v = rng.normal(6, 2, 10)
    by_shift = retention(np.tile(v, (3, 1)), np.tile(v + 4, (2, 1)), np.zeros(10))
    assert by_shift.ci[1] - by_shift.ci[0] > 0.02
    with pytest.raises(ValueError, match="on the same shifts"):
        retention(t, n[:, :5], rnd)


def test_gpi_and_lorenz_curve_by_hand() -> None:
    """Two zones of equal crime, patrol .2/.8: Lorenz (0,0) (.5,.2) (1,1), area .35, GPI .3."""
    x, y = lorenz([5, 5], [2, 8])
    assert x.tolist() == [0.0, 0.5, 1.0] and y == pytest.approx([0.0, 0.2, 1.0])
    assert gini_policing_index([5, 5], [2, 8]) == pytest.approx(0.3)
    assert gini_policing_index([8, 5], [8, 5]) == pytest.approx(0.0)  # proportional
    # a zone patrolled with no crime sorts last: (0,0) (.5,.25) (1,.5) (1,1), area .25
    x, y = lorenz([1, 1, 0], [1, 1, 2])
    assert x.tolist() == [0.0, 0.5, 1.0, 1.0] and y == pytest.approx([0, 0.25, 0.5, 1.0])
    assert gini_policing_index([1, 1, 0], [1, 1, 2]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="some crime and some patrol"):
        lorenz([0, 0], [1, 1])


def test_plain_gini_by_hand() -> None:
    """Σ|xᵢ − xⱼ| ÷ (2 n² x̄): all on one of four, (n − 1) ÷ n; 1, 2, 3, 4: 20 ÷ 80."""
    assert gini([0, 0, 0, 7]) == pytest.approx(0.75)
    assert gini([4, 1, 3, 2]) == pytest.approx(0.25)  # order does not matter
    assert gini([5, 5, 5]) == pytest.approx(0.0)
    assert gini([0] * 90 + [3] * 10) == pytest.approx(0.9)  # equal time on k of n: 1 − k/n
    with pytest.raises(ValueError, match="non-negative amounts"):
        gini([0, 0])
