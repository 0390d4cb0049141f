"""Incidents sampled from the forecast (``incidents="sample"``) follow the risk.

Statistical checks use a fixed seed, so they are deterministic; the stated
false-alarm rate is what each check would have over random seeds.
"""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd
import pytest
import sumolib
from scipy import stats
from testkit import TZ, WEST_IN

from patrol_sim.incidents import sample_from_risk

ALPHA = 1e-3  # false-alarm rate of each statistical check
DATE = "2024-10-01"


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


# ------------------------------------------------- in the env, over its shift


def test_env_samples_each_hour_from_that_hours_risk(crossroads_env) -> None:
    """Risk that changes by the hour of day: each edge's incidents fall in the hours its risk
    names, as many as each hour's risk says, none in the hours without risk."""
    a, b = "n1_1-n2_1", WEST_IN
    daily_a, daily_b = np.zeros(24), np.zeros(24)
    daily_a[[15, 16, 20]] = [3.0, 3.0, 0.5]
    daily_b[[18, 22]] = 2.0
    env = crossroads_env({"daily": {a: daily_a, b: daily_b}}, incidents="sample")
    midnight = pd.Timestamp(DATE).tz_localize(TZ)
    seeds = 20
    counts = np.zeros((2, 24))
    for seed in range(seeds):
        env.reset(seed=seed, options={"date": DATE})
        inc = env.incidents
        hour = (midnight + pd.to_timedelta(inc.t, unit="s")).hour  # local hour of each
        names = np.array(env.road.ids)[inc.edge]
        assert set(names) <= {a, b}
        for k, e in enumerate((a, b)):
            np.add.at(counts[k], hour[names == e], 1)
    expected = seeds * np.stack([daily_a, daily_b])
    assert np.all(counts[expected == 0] == 0)  # no risk in that hour (or edge): no incident
    pos = expected > 0
    chi2 = float((((counts - expected) ** 2)[pos] / expected[pos]).sum())
    assert chi2 < stats.chi2.ppf(1 - ALPHA, pos.sum()), (counts[pos], expected[pos])


@pytest.mark.parametrize(("date", "hours"), [("2024-03-09", 7), ("2024-11-02", 9)])
def test_sampled_incidents_fall_in_the_shift_on_the_edges_the_risk_names(
    crossroads_env, date: str, hours: int
) -> None:
    """Night shifts across the DST changes (7 h and 9 h): every sampled incident occurs inside
    the shift, in each of its real hours, on a lane of an edge that has risk."""
    risky = {"n1_1-n2_1": 1.0, "n2_1-n2_2": 1.0, WEST_IN: 1.0}
    env = crossroads_env(
        {"start": dt.date.fromisoformat(date), "end": dt.date.fromisoformat(date), "risk": risky},
        incidents="sample",
        shift="MIDNIGHT",
    )
    net = sumolib.net.readNet(str(env.scenario.net))
    lanes = {e: net.getEdge(e).getLanes()[0].getShape() for e in risky}
    in_hour = np.zeros(hours)
    for seed in range(4):
        env.reset(seed=seed, options={"date": date})
        inc = env.incidents
        assert inc.n > 0
        assert env.t_end - env.t0 == hours * 3600.0
        assert np.all((inc.t >= env.t0) & (inc.t < env.t_end))
        np.add.at(in_hour, ((inc.t - env.t0) // 3600).astype(int), 1)
        for e, x, y in zip(np.array(env.road.ids)[inc.edge], inc.x, inc.y, strict=True):
            assert e in risky
            _, off = sumolib.geomhelper.polygonOffsetAndDistanceToPoint((x, y), lanes[e])
            assert off < 0.5, (e, off)  # on the lane's centre line (its shape, not the edge's)
    # 3 incidents an hour expected, 12 over 4 seeds: an hour with none has odds of e^-12
    assert np.all(in_hour > 0), in_hour


def test_a_sampled_incident_on_the_patrols_path_is_intercepted(crossroads_env) -> None:
    """Risk on the four edges of the middle row; the patrol drives up and down that row for an
    hour. Each sampled incident is caught exactly when the patrol's track (every step) passes
    within 40 m of it within the window; on the patrol's path nearly all are."""
    row = ("n0_1-n1_1", "n1_1-n2_1", "n2_1-n1_1", "n1_1-n0_1")
    window_s = 120.0
    env = crossroads_env(
        {"risk": dict.fromkeys(row, 10.0)},
        incidents="sample",
        intercept_window_s=window_s,
        record_every_s=1.0,
    )
    env.reset(seed=1, options={"date": DATE})
    while env.t < env.t0 + 3600.0:
        _, _, term, trunc, _ = env.step(2 if env.road.ids[env.current_edge()] in row[::2] else 4)
        assert not (term or trunc)
        assert env.road.ids[env.current_edge()] in row  # east, U-turn, west, U-turn, ...
    inc, traj = env.incidents, env.trajectory()
    settled = inc.t + window_s <= traj[-1, 0]  # their window has passed
    assert settled.sum() > 20  # 40 an hour expected
    age = traj[None, :, 0] - inc.t[:, None]
    dist = np.hypot(traj[None, :, 1] - inc.x[:, None], traj[None, :, 2] - inc.y[:, None])
    seen = ((age >= 0) & (age <= window_s) & (dist <= 40.0)).any(axis=1)
    np.testing.assert_array_equal(env.tracker.caught[settled], seen[settled])
    assert seen[settled].mean() > 0.9
    assert env.stats["intercepted"] == int(env.tracker.caught.sum())
