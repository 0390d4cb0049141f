"""Risk tables (docs/risk.md) from historical hour-of-week rates.

Why: the environment needs ``zone_risk`` / ``edge_risk`` before any forecaster
exists, and the hour-of-week historical average is the baseline every crime
analyst starts from. The forecaster replaces ``zone_risk`` later; ``edge_zone``
(from :mod:`forecasting.space.snap`) and ``edge_risk`` (:mod:`patrol_io.risk_tables`) stay the same.

- ``rate[z, h]`` = severity-weighted incidents of zone ``z`` in local
  hour-of-week ``h`` (0 = Monday 00:00) over the fit range, divided by how many
  times that local hour occurred in the fit range (DST-aware).
- ``zone_risk(z, t) = rate[z, how(t)]`` for every local hour ``t`` of the window.
- ``edge_risk(e, t) = Σ_z zone_risk(z, t) · share(z, e)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from patrol_io.risk_tables import RiskTableError, hourly_table, local_hours, to_local

HOURS_PER_WEEK = 168


def hour_of_week(hours: pd.DatetimeIndex) -> np.ndarray:
    return np.asarray(hours.day_of_week * 24 + hours.hour, dtype=np.int64)


@dataclass
class HourOfWeekRates:
    zone_ids: list[str]
    rates: np.ndarray  # [Z, 168] expected severity-weighted incidents per hour
    counts: np.ndarray  # [Z, 168] expected incidents per hour
    timezone: str
    fit_start: pd.Timestamp
    fit_end: pd.Timestamp


def fit_hour_of_week(
    incidents: pd.DataFrame,
    zone_of: np.ndarray,
    zone_ids: list[str],
    *,
    fit_start: str | pd.Timestamp,
    fit_end: str | pd.Timestamp,
    timezone: str,
    weight: str = "severity",
    shrink_weeks: float = 0.0,
) -> HourOfWeekRates:
    """Hour-of-week historical average per zone over local [fit_start, fit_end).

    ``zone_of`` is each incident's zone id (None outside every zone: not counted).
    ``shrink_weeks`` > 0 pulls each zone's sparse hour-of-week cells toward the
    separable estimate (zone mean rate × the citywide hour-of-week profile) with
    that many pseudo-weeks of weight: ``(S[z,h] + k·sep[z,h]) / (n[h] + k)``;
    0 (default) is the plain average.
    """
    start, end = to_local(fit_start, timezone), to_local(fit_end, timezone)
    hours = local_hours(start, end, timezone)
    if len(hours) == 0:
        msg = f"fit range [{fit_start}, {fit_end}) holds no hour: give fit_end after fit_start"
        raise RiskTableError(msg)
    occurrences = np.bincount(hour_of_week(hours), minlength=HOURS_PER_WEEK).astype(float)
    t = pd.DatetimeIndex(pd.to_datetime(incidents["time"], utc=True)).tz_convert(timezone)
    index = {z: i for i, z in enumerate(zone_ids)}
    zi = np.array([index.get(z, -1) if z is not None else -1 for z in zone_of], dtype=np.int64)
    ok = (t >= start) & (t < end) & (zi >= 0)
    how = hour_of_week(t[ok])
    w = incidents[weight].to_numpy(float)[ok] if weight in incidents else np.ones(int(ok.sum()))
    z = len(zone_ids)
    flat = zi[ok] * HOURS_PER_WEEK + how
    sev = np.bincount(flat, weights=w, minlength=z * HOURS_PER_WEEK).reshape(z, HOURS_PER_WEEK)
    cnt = np.bincount(flat, minlength=z * HOURS_PER_WEEK).reshape(z, HOURS_PER_WEEK)
    k = float(shrink_weeks)
    denom = np.where(occurrences + k > 0, occurrences + k, 1.0)
    n_hours = float(occurrences.sum())

    def separable(total: np.ndarray) -> np.ndarray:
        zone_rate = total.sum(axis=1, keepdims=True) / n_hours  # [Z, 1] per hour
        city = total.sum(axis=0) / np.where(occurrences > 0, occurrences, 1.0)  # [168]
        mean = city @ occurrences / n_hours if n_hours else 0.0
        profile = city / mean if mean > 0 else np.ones(HOURS_PER_WEEK)
        return zone_rate * profile[None, :]

    rates = (sev + k * separable(sev)) / denom if k > 0 else sev / denom
    counts = (cnt + k * separable(cnt.astype(float))) / denom if k > 0 else cnt / denom
    return HourOfWeekRates(
        zone_ids=list(zone_ids),
        rates=rates,
        counts=counts,
        timezone=timezone,
        fit_start=start,
        fit_end=end,
    )


def zone_risk_table(rates: HourOfWeekRates, hours: pd.DatetimeIndex) -> pd.DataFrame:
    """``zone_risk``: (zone_id, hour_start local tz-aware, risk), zone-major order."""
    return hourly_table(
        "zone_risk",
        np.array(rates.zone_ids, dtype=object),
        hours,
        rates.rates[:, hour_of_week(hours)],
    )
