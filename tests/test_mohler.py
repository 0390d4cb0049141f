"""The Mohler et al. (2015) grid model recovers known parameters from its own simulations.

Stated tolerance: with ~17 000 events over two years in 50 cells, θ within
±0.05, ω within ±15 %, the background total within ±10 % and per-cell μ
correlated > 0.95 with the truth — both from exact times and from times
rounded to the hour as a zone-hour tensor gives them.
"""

from __future__ import annotations

import numpy as np
import pytest
from testkit import grid_tensor

from forecasting.models.mohler import (
    MohlerGrid,
    events_from_counts,
    fit_events,
    simulate_events,
)

THETA, OMEGA, DAYS = 0.4, 0.5, 730.0


@pytest.fixture(scope="module")
def simulated() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    mu = rng.uniform(0.05, 0.5, size=50)
    cells, times = simulate_events(mu, theta=THETA, omega=OMEGA, period_days=DAYS, rng=rng)
    return mu, cells, times


def _check(fit, mu: np.ndarray) -> None:
    assert fit.theta == pytest.approx(THETA, abs=0.05)
    assert fit.omega == pytest.approx(OMEGA, rel=0.15)
    assert fit.mu.sum() == pytest.approx(mu.sum(), rel=0.10)
    assert np.corrcoef(fit.mu, mu)[0, 1] > 0.95


def test_em_recovers_parameters_from_exact_times(simulated) -> None:
    mu, cells, times = simulated
    fit = fit_events(cells, times, n_cells=len(mu), period_days=DAYS)
    _check(fit, mu)
    assert np.all(np.diff(fit.log_likelihood[-20:]) > -1e-6)  # EM does not go downhill


def test_grid_forecaster_recovers_parameters_from_an_hourly_tensor(simulated) -> None:
    mu, cells, times = simulated
    counts = np.zeros((int(DAYS * 24), len(mu)), np.float32)
    np.add.at(counts, (np.floor(times * 24).astype(int), cells), 1.0)
    c2, t2 = events_from_counts(counts)
    assert len(t2) == len(times)
    tensor = grid_tensor(counts, n_cols=10, tz="UTC")
    model = MohlerGrid(target="counts", diurnal=False).fit(tensor)
    assert model.params is not None
    _check(model.params, mu)
    # a burst of events raises the next hours' forecast in that cell and decays
    counts2 = counts.copy()
    counts2[-1, 7] += 5
    burst = model.predict(grid_tensor(counts2, n_cols=10, tz="UTC"), horizon=48)
    calm = model.predict(tensor, horizon=48)
    lift = burst[:, 7] - calm[:, 7]
    assert lift[0] > 0 and np.all(np.diff(lift) < 0)
    # offspring of 5 events half an hour before the origin, over the next two days
    th, om = model.params.theta, model.params.omega
    expected = 5 * th * np.exp(-om / 48) * (1 - np.exp(-2 * om))
    assert lift.sum() == pytest.approx(expected, rel=1e-6)
    np.testing.assert_allclose(np.delete(burst, 7, axis=1), np.delete(calm, 7, axis=1))
