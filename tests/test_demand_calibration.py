"""Demand calibration on cases small enough to check by hand (docs/networks.md).

The real DC build runs these end to end (tests/test_nets_dc.py); here each
piece is held against numbers worked out on paper.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sumo_nets.demand import (
    N_HOURS,
    EdgeCount,
    count_fit,
    fit_route_flows,
    geh,
    hourly_shares,
    hourly_targets,
    write_route_flows,
)


def test_geh_by_hand() -> None:
    assert geh(150.0, 100.0) == pytest.approx(math.sqrt(20.0))  # 2·50² / 250
    assert geh(100.0, 150.0) == geh(150.0, 100.0)  # symmetric
    assert geh(0.0, 8.0) == pytest.approx(4.0)  # 2·64 / 8 = 16
    assert geh(400.0, 400.0) == 0.0
    assert geh(0.0, 0.0) == 0.0  # nothing counted, nothing modelled
    assert geh(1100.0, 1000.0) < 5 < geh(1200.0, 1000.0)  # the usual acceptance line


def test_hourly_shares_and_targets() -> None:
    shares = hourly_shares()
    assert len(shares) == N_HOURS == 32
    assert sum(shares[:24]) == pytest.approx(1.0)
    assert shares[24:] == shares[:8]  # the next morning repeats the profile
    targets = hourly_targets([EdgeCount("a", 1000.0, "test"), EdgeCount("b", 240.0, "test")])
    assert len(targets) == 32
    for h, per_edge in enumerate(targets):
        assert per_edge == {"a": round(1000 * shares[h]), "b": round(240 * shares[h])}
    scaled = hourly_targets([EdgeCount("a", 1000.0, "test")], scale=0.5)
    assert [t["a"] for t in scaled] == [round(500 * s) for s in shares]
    assert abs(sum(t["a"] for t in targets[:24]) - 1000) <= 12  # rounding, at most 0.5 an hour


def test_route_flows_solve_an_exact_case() -> None:
    """r0 = a-b, r1 = b-c, r2 = c: counts a 100, b 300, c 250 -> flows 100, 200, 50."""
    routes = [["a", "b"], ["b", "c"], ["c", "d"]]
    flows = fit_route_flows(routes, {"a": 100.0, "b": 300.0, "c": 250.0})
    np.testing.assert_allclose(flows, [100.0, 200.0, 50.0], rtol=1e-4)


def test_route_flows_weigh_errors_like_geh_and_stay_non_negative() -> None:
    """One route over a (100/day) and b (50/day): no flow meets both.

    The fit weighs each count's squared error by 1/(count + 10), so the flow is
    (100/110 + 50/60) / (1/110 + 1/60) = 67.65, not the unweighted 75; the second
    route (b only) would need a negative flow and gets 0.
    """
    flows = fit_route_flows([["a", "b"], ["b"]], {"a": 100.0, "b": 50.0})
    assert flows[0] == pytest.approx((100 / 110 + 50 / 60) / (1 / 110 + 1 / 60), rel=1e-4)
    assert flows[1] == pytest.approx(0.0, abs=1e-6)


def test_route_flows_to_vehicles_and_their_count_fit(tmp_path: Path) -> None:
    """Flows become vehicles hour by hour (stochastic rounding), and count_fit measures them."""
    routes = [["a", "b"], ["b", "c"]]
    flows = np.array([240.0, 120.0])  # vehicles per day
    out = tmp_path / "bg.rou.xml"
    n = write_route_flows(routes, flows, out, seed=3, prefix="bg")
    # each route-hour gets floor or ceil of flow x share (stochastic rounding), so the total
    # is the expected 32-hour volume give or take a sum of Bernoulli draws
    expected = np.outer(flows, hourly_shares())
    frac = expected - np.floor(expected)
    sd = math.sqrt(float((frac * (1 - frac)).sum()))
    assert abs(n - expected.sum()) < 4 * sd
    again = tmp_path / "again.rou.xml"
    assert write_route_flows(routes, flows, again, seed=3, prefix="bg") == n
    assert again.read_text() == out.read_text()  # seeded
    targets = hourly_targets(
        [EdgeCount("a", 240.0, "t"), EdgeCount("b", 360.0, "t"), EdgeCount("c", 120.0, "t")]
    )
    fit = count_fit(out, targets)
    assert fit["vehicles"] == n and fit["counted_edges"] == 3
    day = fit["per_edge"]
    assert day["a"]["target_day"] == sum(t["a"] for t in targets[:24])
    # achieved counts are the routes' passes: b is on both routes
    assert day["b"]["achieved_day"] == day["a"]["achieved_day"] + day["c"]["achieved_day"]
    assert fit["geh_lt5_share"] == 1.0  # a few vehicles an hour: every edge-hour within GEH 5


def test_count_fit_by_hand(tmp_path: Path) -> None:
    """Edge a: 3 vehicles against 3 in hour 0, 40 against 4 in hour 1, 5 against 0 in hour 2."""
    lines = ['<routes><route id="r" edges="a"/>']
    departs = [10.0, 20.0, 30.0] + [3600.0 + 60 * k for k in range(40)]
    departs += [7200.0 + 60 * k for k in range(5)]
    lines += [f'<vehicle id="v{k}" depart="{t}" route="r"/>' for k, t in enumerate(departs)]
    (tmp_path / "r.rou.xml").write_text("".join(lines) + "</routes>")
    targets = [{"a": 3}, {"a": 4}] + [{"a": 0}] * (N_HOURS - 2)
    fit = count_fit(tmp_path / "r.rou.xml", targets)
    assert fit["vehicles"] == 48
    assert fit["edge_hours"] == 3  # hours where target and model are both 0 do not count
    # GEH 0 in hour 0, sqrt(2·36²/44) = 7.68 in hour 1, sqrt(2·25/5) = 3.16 in hour 2
    assert fit["geh_lt5_share"] == pytest.approx(2 / 3, abs=1e-4)
    assert fit["geh_median"] == pytest.approx(math.sqrt(10.0), abs=1e-3)
    row = fit["per_edge"]["a"]
    assert row["target_day"] == 7 and row["achieved_day"] == 48
    assert row["geh_mean_hour"] == pytest.approx(geh(48 / 24, 7 / 24), abs=1e-3)
