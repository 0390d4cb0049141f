"""Incidents sampled from the forecast (``incidents="sample"``) follow the risk.

Statistical checks use a fixed seed, so they are deterministic; the stated
false-alarm rate is what each check would have over random seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from patrol_sim.incidents import sample_from_risk

ALPHA = 1e-3  # false-alarm rate of each statistical check


def _shapes(n_edges: int) -> list[np.ndarray]:
    """Edge e: a two-segment polyline from (0, 10e) to (50, 10e) to (50, 10e + 30)."""
    return [
        np.array([[0.0, 10.0 * e], [50.0, 10.0 * e], [50.0, 10.0 * e + 30.0]])
        for e in range(n_edges)
    ]


def test_counts_per_edge_hour_follow_the_risk() -> None:
    rng = np.random.default_rng(0)
    hours, edges, draws = 8, 6, 400
    risk = rng.gamma(1.0, 0.5, size=(hours, edges))
    risk[2, 3] = risk[5, 0] = 0.0
    t0 = 54_000.0
    counts = np.zeros((hours, edges))
    for _ in range(draws):
        inc = sample_from_risk(rng, risk, t0, _shapes(edges))
        assert np.all(np.diff(inc.t) >= 0)  # sorted in time
        h = ((inc.t - t0) // 3600).astype(int)  # the hour it occurs in ...
        assert h.min() >= 0 and h.max() < hours
        np.add.at(counts, (h, inc.edge), 1)  # ... is the edge-hour it was drawn for
        assert np.all(inc.severity == 1.0)
    assert counts[2, 3] == 0 and counts[5, 0] == 0  # no risk, no incident
    expected = draws * risk
    pos = expected > 0
    # Poisson cells: sum of squared Pearson residuals ~ chi2(cells) under the risk
    chi2 = float((((counts - expected) ** 2)[pos] / expected[pos]).sum())
    assert chi2 < stats.chi2.ppf(1 - ALPHA, pos.sum()), chi2
    # and the total is a Poisson(sum of risk) count
    total = counts.sum()
    lo, hi = stats.poisson.ppf([ALPHA / 2, 1 - ALPHA / 2], expected.sum())
    assert lo <= total <= hi


def test_sampled_incidents_lie_on_their_edge_uniformly_in_time_and_along_it() -> None:
    rng = np.random.default_rng(1)
    shapes = _shapes(3)
    risk = np.full((4, 3), 50.0)
    inc = sample_from_risk(rng, risk, 0.0, shapes)
    # on the polyline of their edge: x in [0, 50] on the first leg, or x = 50 on the second
    y0 = 10.0 * inc.edge
    on_first = np.isclose(inc.y, y0) & (inc.x >= 0) & (inc.x <= 50)
    on_second = np.isclose(inc.x, 50.0) & (inc.y >= y0) & (inc.y <= y0 + 30)
    assert np.all(on_first | on_second)
    # uniform along the 80 m: 5/8 of them on the first 50 m
    share_first = float(on_first.mean())
    n = len(inc.t)
    sd = np.sqrt(0.625 * 0.375 / n)
    assert abs(share_first - 0.625) < stats.norm.ppf(1 - ALPHA / 2) * sd
    # uniform within the hour: Kolmogorov-Smirnov on the offsets
    offsets = (inc.t % 3600.0) / 3600.0
    assert stats.kstest(offsets, "uniform").pvalue > ALPHA


def test_env_samples_its_shift_from_the_edge_risk(crossroads_env) -> None:
    """Episode counts of the env's sampled incidents average the shift's total risk."""
    env = crossroads_env({"risk": {"n1_1-n2_1": 2.0, "n0_1-n1_1": 0.5}}, incidents="sample")
    counts = []
    for seed in range(40):
        env.reset(seed=seed, options={"date": "2024-10-01"})
        counts.append(env.episode_metrics()["incidents"])
    mean_total = 8 * (2.0 + 0.5)  # expected incidents in an 8-hour shift
    se = np.sqrt(mean_total / len(counts))
    assert np.mean(counts) == pytest.approx(mean_total, abs=stats.norm.ppf(1 - ALPHA / 2) * se)
