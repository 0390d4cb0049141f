"""The self-exciting grid model of Mohler et al. (2015), fitted by EM.

Per cell ``n`` the intensity (events per day) is

    λ_n(t) = μ_n · p(t) + Σ_{t_i < t, same cell} θ ω exp(−ω (t − t_i))

with a per-cell background rate ``μ_n``, a shared branching ratio ``θ``
(expected offspring per event) and decay ``ω`` (1/days). ``p(t)`` is an
optional hour-of-week profile (mean 1; Mohler's model has ``p ≡ 1``). EM
(Veen & Schoenberg 2008; Mohler 2015 Appendix) alternates the branching
probabilities of each event — background, or triggered by an earlier event
in its cell — with closed-form updates of μ, θ, ω. Pairs further apart than
``max_lag_days`` are ignored (their kernel weight is negligible).

Zone-hour tensors give event times to the hour: events are placed at bin
centres, and events in the same hour do not trigger each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from forecasting.models.baselines import (
    Forecaster,
    ForecastInputError,
    future_hours,
    history_view,
    hour_of_week,
    hour_of_week_profile,
    target_array,
)
from forecasting.space.tensors import HourlyTensor

OMEGA_RANGE = (1e-3, 1e2)  # 1/day: decay between ~15 minutes and ~3 years


@dataclass
class MohlerFit:
    mu: np.ndarray  # [N] background events/day per cell
    theta: float
    omega: float  # 1/day
    iterations: int
    log_likelihood: list[float] = field(default_factory=list)


def _pairs(cells: np.ndarray, times: np.ndarray, max_lag: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i earlier, j later) in the same cell within ``max_lag``; vectorised."""
    order = np.lexsort((times, cells))
    c, t = cells[order], times[order]
    parents: list[np.ndarray] = []
    children: list[np.ndarray] = []
    n = len(t)
    lag = 1
    active = np.arange(n - 1)
    while active.size:
        j = active + lag
        ok = (j < n) & (c[np.minimum(j, n - 1)] == c[active])
        i, j = active[ok], j[ok]
        dt = t[j] - t[i]
        within = dt <= max_lag
        keep = within & (dt > 0)
        parents.append(order[i[keep]])
        children.append(order[j[keep]])
        active = i[within]
        lag += 1
    if not parents:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(parents), np.concatenate(children)


def fit_events(
    cells: np.ndarray,
    times: np.ndarray,
    *,
    n_cells: int,
    period_days: float,
    background_profile: np.ndarray | None = None,
    profile_integral: float | None = None,
    max_lag_days: float = 60.0,
    max_iter: int = 300,
    tol: float = 1e-6,
    theta0: float = 0.5,
    omega0: float = 1.0,
) -> MohlerFit:
    """EM for μ, θ, ω from events (cell index, time in days from the window start).

    ``background_profile`` is p(t_j) at each event, ``profile_integral`` the
    integral of p over the window in days (both default to the flat model).
    """
    cells = np.asarray(cells, np.int64)
    times = np.asarray(times, float)
    if cells.shape != times.shape:
        msg = f"cells {cells.shape} and times {times.shape} differ"
        raise ForecastInputError(msg)
    if len(times) == 0:
        return MohlerFit(np.zeros(n_cells), 0.0, omega0, 0)
    prof = np.ones(len(times)) if background_profile is None else np.asarray(background_profile)
    integral = period_days if profile_integral is None else float(profile_integral)
    pi, pj = _pairs(cells, times, max_lag_days)
    dt = times[pj] - times[pi]
    counts = np.bincount(cells, minlength=n_cells).astype(float)
    mu = np.maximum(counts, 0.5) / (2.0 * integral)
    theta, omega = theta0, omega0
    lls: list[float] = []
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - it is reported
        g = theta * omega * np.exp(-omega * dt)
        bg = mu[cells] * prof
        lam = bg + np.bincount(pj, weights=g, minlength=len(times))
        p_bg = bg / lam
        p_tr = g / lam[pj]
        # log-likelihood at the current parameters (for monitoring convergence)
        compensator = mu.sum() * integral + theta * np.sum(
            1.0 - np.exp(-omega * (period_days - times))
        )
        lls.append(float(np.log(lam).sum() - compensator))
        mu_new = np.bincount(cells, weights=p_bg, minlength=n_cells) / integral
        s_tr = p_tr.sum()
        theta_new = s_tr / max(float(np.sum(1.0 - np.exp(-omega * (period_days - times)))), 1e-12)
        # with (almost) no triggering left, ω is not identified: keep it in a sane range
        omega_new = s_tr / max(float(np.sum(p_tr * dt)), 1e-12) if s_tr > 1e-9 else omega
        omega_new = float(np.clip(omega_new, OMEGA_RANGE[0], OMEGA_RANGE[1]))
        change = max(
            float(np.max(np.abs(mu_new - mu))) / max(float(mu.max()), 1e-12),
            abs(theta_new - theta),
            abs(omega_new - omega) / max(omega, 1e-12),
        )
        mu, theta, omega = mu_new, float(theta_new), float(omega_new)
        if change < tol:
            break
    return MohlerFit(mu=mu, theta=theta, omega=omega, iterations=it, log_likelihood=lls)


def simulate_events(
    mu: np.ndarray,
    *,
    theta: float,
    omega: float,
    period_days: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw (cells, times) from the model by branching (flat background)."""
    mu = np.asarray(mu, float)
    n_bg = rng.poisson(mu * period_days)
    cells = np.repeat(np.arange(len(mu)), n_bg)
    times = rng.uniform(0.0, period_days, size=len(cells))
    all_c, all_t = [cells], [times]
    while len(cells):
        kids = rng.poisson(theta, size=len(cells))
        cells = np.repeat(cells, kids)
        times = np.repeat(times, kids) + rng.exponential(1.0 / omega, size=int(kids.sum()))
        keep = times < period_days
        cells, times = cells[keep], times[keep]
        all_c.append(cells)
        all_t.append(times)
    c, t = np.concatenate(all_c), np.concatenate(all_t)
    order = np.argsort(t, kind="stable")
    return c[order], t[order]


def events_from_counts(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cells, times in days at hour-bin centres) of a ``[T, Z]`` count array."""
    c = np.rint(np.asarray(counts)).astype(np.int64)
    rows, cols = np.nonzero(c > 0)
    reps = c[rows, cols]
    return np.repeat(cols, reps), (np.repeat(rows, reps) + 0.5) / 24.0


class MohlerGrid(Forecaster):
    """Mohler et al. (2015) on the zones, behind the ``Forecaster`` interface.

    Fitted once on the training months' incident counts (μ, θ, ω frozen); at
    prediction the excitation comes from the history's events up to the
    origin. The expected count in hour k after the origin is
    μ·p(h)/24 + θ·Σ_i [e^{−ω(k)/24} − e^{−ω(k+1)/24}]·e^{−ω(t₀ − t_i)}; for
    the severity target it is multiplied by the zone's mean severity per
    incident in the training months.
    """

    name = "mohler"

    def __init__(
        self,
        *,
        target: str = "severity",
        diurnal: bool = True,
        max_lag_days: float = 30.0,
        fit_days: int | None = 365,
    ) -> None:
        super().__init__(target=target)
        self.diurnal = diurnal
        self.max_lag_days = max_lag_days
        self.fit_days = fit_days  # EM on the last this-many training days (None: all)
        self.params: MohlerFit | None = None
        self._profile = np.ones(168)
        self._severity_per_event: np.ndarray | None = None

    def fit(self, train: HourlyTensor, *, incidents: pd.DataFrame | None = None) -> MohlerGrid:
        if self.fit_days is not None and len(train.hours) > 24 * self.fit_days:
            train = history_view(
                train, len(train.hours), start=len(train.hours) - 24 * self.fit_days
            )
        cells, times = events_from_counts(train.counts)
        how = hour_of_week(train.hours)
        if self.diurnal:
            self._profile = hour_of_week_profile(train.counts, train.hours)
        prof_hour = self._profile[how]
        hour_idx = np.rint(times * 24 - 0.5).astype(np.int64)
        self.params = fit_events(
            cells,
            times,
            n_cells=train.n_zones,
            period_days=len(train.hours) / 24.0,
            background_profile=prof_hour[hour_idx] if len(hour_idx) else None,
            profile_integral=float(prof_hour.sum() / 24.0),
            max_lag_days=self.max_lag_days,
        )
        n = train.counts.sum(axis=0)
        s = train.severity.sum(axis=0)
        overall = s.sum() / n.sum() if n.sum() > 0 else 1.0
        self._severity_per_event = np.where(n > 0, s / np.maximum(n, 1e-9), overall)
        return self

    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        if self.params is None or self._severity_per_event is None:
            msg = "MohlerGrid.predict called before fit"
            raise ForecastInputError(msg)
        mu, theta, omega = self.params.mu, self.params.theta, self.params.omega
        lag_h = int(self.max_lag_days * 24)
        recent = history.counts[-lag_h:]
        age_days = (len(recent) - np.arange(len(recent)) - 0.5) / 24.0  # origin − bin centre
        decay = np.exp(-omega * age_days) @ recent  # [Z] Σ_i e^{−ω(t0 − t_i)}
        k = np.arange(horizon + 1) / 24.0
        hour_mass = np.exp(-omega * k[:-1]) - np.exp(-omega * k[1:])  # [H]
        how = hour_of_week(future_hours(history, horizon))
        expected = (self._profile[how][:, None] * mu[None, :]) / 24.0 + theta * hour_mass[
            :, None
        ] * decay[None, :]
        if self.target == "severity":
            expected = expected * self._severity_per_event[None, :]
        return expected

    def describe(self) -> dict[str, Any]:
        p = self.params
        return {
            **super().describe(),
            "diurnal": self.diurnal,
            "fit_days": self.fit_days,
            "theta": None if p is None else p.theta,
            "omega_per_day": None if p is None else p.omega,
            "em_iterations": None if p is None else p.iterations,
        }


# keep target_array importable from here for callers that only know this module
__all__ = [
    "MohlerFit",
    "MohlerGrid",
    "events_from_counts",
    "fit_events",
    "simulate_events",
    "target_array",
]
