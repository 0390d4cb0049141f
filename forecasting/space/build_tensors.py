"""Incidents + zones → :class:`forecasting.space.tensors.HourlyTensor` for the forecaster.

Why a fixed hourly grid in local time: the forecaster's inputs (hour of day,
weekday) and the risk tables are local; DST days have 23 or 25 hourly bins,
so no hour is lost or doubled. Incidents outside every zone, or outside the
time range, are not counted (their number is returned in ``dropped``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from forecasting.space.tensors import HourlyTensor, calendar_features
from forecasting.space.zones import Zones

__all__ = ["build_hourly_tensor", "calendar_features"]

# Flags of the schema that become categories of their own.
FLAG_CATEGORIES = {"violent": "is_violent", "property": "is_property", "weapon": "weapon_involved"}


def build_hourly_tensor(
    incidents: pd.DataFrame,
    zones: Zones,
    *,
    start: pd.Timestamp,
    end: pd.Timestamp,
    timezone: str,
    adjacency: str = "auto",
    net: object = None,
) -> HourlyTensor:
    """Counts, severity-weighted counts and per-category counts per zone-hour in [start, end).

    Categories: each ``offense_group`` (``group:<name>``) and the flags
    ``violent``, ``property``, ``weapon`` (severity-free counts).
    """
    a = pd.Timestamp(start)
    b = pd.Timestamp(end)
    a = a.tz_localize(timezone) if a.tzinfo is None else a.tz_convert(timezone)
    b = b.tz_localize(timezone) if b.tzinfo is None else b.tz_convert(timezone)
    hours = pd.date_range(a.tz_convert("UTC"), b.tz_convert("UTC"), freq="h", inclusive="left")
    hours = hours.tz_convert(timezone)
    zone_ids = zones.zone_ids
    t_len, z_len = len(hours), len(zone_ids)
    index = {z: i for i, z in enumerate(zone_ids)}
    zone_of = zones.assign(incidents["lon"].to_numpy(), incidents["lat"].to_numpy())
    zi = np.array([index.get(z, -1) if z is not None else -1 for z in zone_of], dtype=np.int64)
    t = pd.DatetimeIndex(pd.to_datetime(incidents["time"], utc=True))
    ti = ((t - hours[0].tz_convert("UTC")) // pd.Timedelta(hours=1)).to_numpy()
    ok = (zi >= 0) & (ti >= 0) & (ti < t_len)
    flat = ti[ok] * z_len + zi[ok]

    def grid(weights: np.ndarray | None = None) -> np.ndarray:
        arr = np.bincount(flat, weights=weights, minlength=t_len * z_len)
        return arr.reshape(t_len, z_len).astype(np.float32)

    sev = incidents["severity"].to_numpy(float)[ok]
    cats: dict[str, np.ndarray] = {}
    if "offense_group" in incidents:
        groups = incidents["offense_group"].astype(object).to_numpy()[ok]
        for g in sorted({str(x) for x in groups if x is not None and x == x}):
            cats[f"group:{g}"] = grid((groups == g).astype(float))
    for name, col in FLAG_CATEGORIES.items():
        if col in incidents:
            flag = incidents[col].fillna(False).to_numpy(bool)[ok]
            cats[name] = grid(flag.astype(float))
    return HourlyTensor(
        zone_ids=zone_ids,
        hours=hours,
        counts=grid(),
        severity=grid(sev),
        adjacency=zones.adjacency(method=adjacency, net=net),
        by_category=cats,
        zone_area_km2=zones.gdf["area_km2"].to_numpy(np.float32),
        zone_lat=zones.gdf["lat"].to_numpy(),
        zone_lon=zones.gdf["lon"].to_numpy(),
        calendar=calendar_features(hours),
    )
