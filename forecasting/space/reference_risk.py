"""The two reference risks a forecast is judged against on patrol: uniform and the oracle.

Both are written as the three risk tables of :mod:`patrol_io.risk_tables`, on the
scenario's zones, so the environment reads them as it reads any forecast:

- **uniform**: the same risk on every metre of road in every hour (no forecast at
  all): ``edge_zone`` holds length shares, ``zone_risk`` is ``total_per_hour`` times
  the zone's share of the road length, so ``edge_risk`` is ``total_per_hour`` ×
  the edge's share of the road.
- **oracle**: what a perfect forecast of *where* would say: each patrol shift's own
  incidents (the held-out ones being scored), spread over the roads by the KDE of the
  risk stage (docs/risk.md, "Edge shares": Gaussian kernel on road samples, the same
  bandwidth), their severity mass divided evenly over the shift's hours.
  ``zone_risk(z, t)`` is the KDE mass in zone ``z`` of the shift containing ``t`` per
  hour; ``edge_zone`` is :func:`forecasting.space.snap.edge_zone_shares` fitted on
  the incidents of the oracle's own window (not the training months'), so within a
  zone the mass lies where that window's incidents are. It knows the future: it is a
  yardstick for scoring, never an input of another forecast.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from forecasting.space.net_geometry import NetGeometry, sample_edges
from forecasting.space.snap import (
    DEFAULT_BANDWIDTH_M,
    DEFAULT_LENGTH_PRIOR,
    DEFAULT_MAX_SNAP_M,
    edge_zone_shares,
    kde_edge_mass,
    snap_incidents,
)
from forecasting.space.zones import Zones
from patrol_io.risk_tables import (
    hourly_table,
    table_path,
    window_hours,
    write_edge_risk,
    write_risk_table,
)
from patrol_io.shifts import SHIFTS, shift_codes


def _road_samples(net: NetGeometry, zones: Zones, bandwidth_m: float) -> tuple:
    """Road samples as the edge shares use them, and each one's zone (None outside all)."""
    spacing = max(2.0, min(10.0, bandwidth_m / 2.5))
    samples = sample_edges(net, spacing_m=spacing)
    lon, lat = net.xy_to_lonlat(samples.x, samples.y)
    return samples, zones.assign(lon, lat)


def _per_zone(values: np.ndarray, s_zone: np.ndarray, zone_ids: list[str]) -> np.ndarray:
    """Sum of a per-sample quantity in each zone, in ``zone_ids`` order."""
    index = {z: k for k, z in enumerate(zone_ids)}
    inside = np.array([z is not None and z in index for z in s_zone])
    codes = np.array([index[z] for z in s_zone[inside]], dtype=np.int64)
    return np.bincount(codes, weights=values[inside], minlength=len(zone_ids))


def _write(out: Path, zone_ids: list[str], hours: pd.DatetimeIndex, zr: np.ndarray,
           edge_zone: pd.DataFrame) -> dict[str, Path]:  # fmt: skip
    """The three tables from ``zr[zone, hour]`` and the shares, into ``out``."""
    zone_risk = hourly_table("zone_risk", np.array(zone_ids, dtype=object), hours, zr)
    return {
        "zone_risk": write_risk_table("zone_risk", zone_risk, table_path(out, "zone_risk")),
        "edge_zone": write_risk_table("edge_zone", edge_zone, table_path(out, "edge_zone")),
        "edge_risk": write_edge_risk(zone_risk, edge_zone, table_path(out, "edge_risk")),
    }


def write_uniform_risk(net: NetGeometry, zones: Zones, *, start: str, end: str, tz: str,
                       total_per_hour: float, out: str | Path,
                       bandwidth_m: float = DEFAULT_BANDWIDTH_M) -> dict[str, Path]:  # fmt: skip
    """Uniform risk per metre of road over the window ``start``..``end`` (inclusive dates)."""
    if total_per_hour <= 0:
        msg = f"uniform risk needs a positive total risk per hour, not {total_per_hour}"
        raise ValueError(msg)
    samples, s_zone = _road_samples(net, zones, bandwidth_m)
    length = _per_zone(samples.ds, s_zone, zones.zone_ids)
    no_incidents = pd.DataFrame({"time": pd.Series([], dtype="datetime64[ns, UTC]"),
                                 "lat": [], "lon": [], "severity": []})  # fmt: skip
    far = pd.Timestamp("1970-01-01", tz="UTC")
    edge_zone = edge_zone_shares(net, zones, no_incidents, fit_start=far, fit_end=far,
                                 bandwidth_m=bandwidth_m, length_prior=1.0)  # fmt: skip
    hours = window_hours(start, end, tz)
    keep = length > 0
    ids = [z for z, k in zip(zones.zone_ids, keep, strict=True) if k]
    share = length[keep] / length[keep].sum()
    zr = np.repeat((total_per_hour * share)[:, None], len(hours), axis=1)
    return _write(Path(out), ids, hours, zr, edge_zone[edge_zone["zone_id"].isin(ids)])


def shift_of_hours(hours: pd.DatetimeIndex) -> np.ndarray:
    """Each local hour's patrol shift as ``YYYY-MM-DD/NAME`` (the date the shift starts on)."""
    local = pd.DatetimeIndex(hours)
    names = np.array(list(SHIFTS))[shift_codes(local.hour.to_numpy())]
    morning = local.hour.to_numpy() < SHIFTS["DAY"][0]  # a MIDNIGHT shift's hours after 0:00
    dates = (
        local.normalize().tz_localize(None) - pd.to_timedelta(morning.astype(np.int64), unit="D")
    ).date
    return np.array([f"{d.isoformat()}/{n}" for d, n in zip(dates, names, strict=True)])


def write_oracle_risk(net: NetGeometry, zones: Zones, incidents: pd.DataFrame, *, start: str,
                      end: str, tz: str, out: str | Path, bandwidth_m: float = DEFAULT_BANDWIDTH_M,
                      length_prior: float = DEFAULT_LENGTH_PRIOR,
                      max_snap_m: float = DEFAULT_MAX_SNAP_M) -> dict[str, Path]:  # fmt: skip
    """The oracle's tables over ``start``..``end``: every shift's own incidents, KDE-spread.

    Only incidents inside the window's hours are read (``incidents``: the schema's
    ``time``, ``lat``, ``lon``, ``severity``); an hour's risk comes from the incidents
    of its own shift alone.
    """
    hours = window_hours(start, end, tz)
    t0, t1 = hours[0].tz_convert("UTC"), (hours[-1] + pd.Timedelta(hours=1)).tz_convert("UTC")
    times = pd.to_datetime(incidents["time"], utc=True)
    inside = incidents[(times >= t0) & (times < t1)].reset_index(drop=True)
    snap = snap_incidents(inside, net, max_distance_m=max_snap_m)
    ok = snap.table["status"].to_numpy() == "snapped"
    inside = inside[ok].reset_index(drop=True)
    x, y = snap.table["x"].to_numpy()[ok], snap.table["y"].to_numpy()[ok]
    local_hour = (
        pd.DatetimeIndex(pd.to_datetime(inside["time"], utc=True)).tz_convert(tz).floor("h")
    )
    inc_shift = shift_of_hours(local_hour)
    hour_shift = shift_of_hours(hours)
    samples, s_zone = _road_samples(net, zones, bandwidth_m)
    zr = np.zeros((len(zones.zone_ids), len(hours)))
    severity = inside["severity"].to_numpy(float)
    for shift in np.unique(inc_shift):
        mine = inc_shift == shift
        mass = kde_edge_mass(net, x[mine], y[mine], severity[mine], samples,
                             bandwidth_m=bandwidth_m)  # fmt: skip
        cols = hour_shift == shift
        zr[:, cols] = (_per_zone(mass, s_zone, zones.zone_ids) / cols.sum())[:, None]
    edge_zone = edge_zone_shares(net, zones, inside, fit_start=t0, fit_end=t1,
                                 bandwidth_m=bandwidth_m, length_prior=length_prior,
                                 max_distance_m=max_snap_m)  # fmt: skip
    ids = sorted(set(edge_zone["zone_id"]))
    rows = [zones.zone_ids.index(z) for z in ids]
    return _write(Path(out), ids, hours, zr[rows], edge_zone)
