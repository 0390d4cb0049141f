"""Risk tables of DESIGN.md from historical hour-of-week rates.

Why: the environment needs ``zone_risk`` / ``edge_risk`` before any forecaster
exists, and the hour-of-week historical average is the baseline every crime
analyst starts from. The forecaster replaces ``zone_risk`` later; ``edge_zone``
(from :mod:`forecasting.snap`) and :func:`edge_risk_table` stay the same.

- ``rate[z, h]`` = severity-weighted incidents of zone ``z`` in local
  hour-of-week ``h`` (0 = Monday 00:00) over the fit range, divided by how many
  times that local hour occurred in the fit range (DST-aware).
- ``zone_risk(z, t) = rate[z, how(t)]`` for every local hour ``t`` of the window.
- ``edge_risk(e, t) = Σ_z zone_risk(z, t) · share(z, e)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import scipy.sparse as sp

HOURS_PER_WEEK = 168
# The window runs from local midnight of its first date to this hour of the day
# after its last date, so the MIDNIGHT shift (23-07) of the last date is covered.
WINDOW_TAIL_HOURS = 8


class RiskTableError(ValueError):
    """Inputs that cannot make risk tables (empty fit range, unknown zones, ...)."""


def _local(ts: str | pd.Timestamp, tz: str) -> pd.Timestamp:
    t = pd.Timestamp(ts)
    return t.tz_localize(tz) if t.tzinfo is None else t.tz_convert(tz)


def hour_of_week(hours: pd.DatetimeIndex) -> np.ndarray:
    return np.asarray(hours.day_of_week * 24 + hours.hour, dtype=np.int64)


def local_hours(start: str | pd.Timestamp, end: str | pd.Timestamp, tz: str) -> pd.DatetimeIndex:
    """Local hour starts in [start, end), tz-aware (23 or 25 hours on DST days)."""
    a = _local(start, tz).tz_convert("UTC")
    b = _local(end, tz).tz_convert("UTC")
    return pd.date_range(a, b, freq="h", inclusive="left").tz_convert(tz)


def window_hours(window_start: str, window_end: str, tz: str) -> pd.DatetimeIndex:
    """Hours a risk window covers: its inclusive dates plus WINDOW_TAIL_HOURS of the next day."""
    start = pd.Timestamp(window_start).normalize()
    end = pd.Timestamp(window_end).normalize() + pd.Timedelta(days=1, hours=WINDOW_TAIL_HOURS)
    return local_hours(start, end, tz)


@dataclass
class HourOfWeekRates:
    zone_ids: list[str]
    rates: np.ndarray  # [Z, 168] expected severity-weighted incidents per hour
    counts: np.ndarray  # [Z, 168] expected incidents per hour
    timezone: str
    fit_start: pd.Timestamp
    fit_end: pd.Timestamp
    n_incidents: int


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
    start, end = _local(fit_start, timezone), _local(fit_end, timezone)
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
        n_incidents=int(ok.sum()),
    )


def _tile_hours(hours: pd.DatetimeIndex, n: int) -> pd.DatetimeIndex:
    """``hours`` repeated ``n`` times (tz kept)."""
    utc = hours.tz_convert("UTC").as_unit("ns")
    return pd.DatetimeIndex(np.tile(utc.asi8, n), dtype="datetime64[ns, UTC]").tz_convert(hours.tz)


def zone_risk_table(rates: HourOfWeekRates, hours: pd.DatetimeIndex) -> pd.DataFrame:
    """``zone_risk``: (zone_id, hour_start local tz-aware, risk), zone-major order."""
    how = hour_of_week(hours)
    z = len(rates.zone_ids)
    return pd.DataFrame(
        {
            "zone_id": np.repeat(np.array(rates.zone_ids, dtype=object), len(hours)).astype(str),
            "hour_start": _tile_hours(hours, z),
            "risk": rates.rates[:, how].ravel().astype(float),
        }
    )


def _edge_risk_parts(
    zone_risk: pd.DataFrame, edge_zone: pd.DataFrame
) -> tuple[pd.Index, pd.DatetimeIndex, sp.csr_matrix, np.ndarray]:
    """(edges, hours, shares [E, Z], zone risk [Z, T]) for ``edge_risk = shares @ zone risk``."""
    unknown = sorted(set(edge_zone["zone_id"]) - set(zone_risk["zone_id"]))
    if unknown:
        msg = (
            f"edge_zone names {len(unknown)} zone(s) that zone_risk lacks (e.g. {unknown[:3]}):"
            " build both from the same zones"
        )
        raise RiskTableError(msg)
    zones = pd.Index(sorted(set(zone_risk["zone_id"])))
    hour_col = pd.DatetimeIndex(zone_risk["hour_start"])
    hours = pd.DatetimeIndex(hour_col.unique()).sort_values()
    zi = zones.get_indexer(zone_risk["zone_id"])
    hi = hours.get_indexer(hour_col)
    zr = np.zeros((len(zones), len(hours)))
    zr[zi, hi] = zone_risk["risk"].to_numpy(float)
    edges = pd.Index(sorted(set(edge_zone["edge_id"])))
    m = sp.csr_matrix(
        (
            edge_zone["share"].to_numpy(float),
            (edges.get_indexer(edge_zone["edge_id"]), zones.get_indexer(edge_zone["zone_id"])),
        ),
        shape=(len(edges), len(zones)),
    )
    return edges, hours, m, zr


def _edge_risk_frame(edges: np.ndarray, hours: pd.DatetimeIndex, er: np.ndarray) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "edge_id": np.repeat(edges.astype(str), len(hours)),
            "hour_start": _tile_hours(hours, len(edges)),
            "risk": er.ravel(),
        }
    )


def edge_risk_table(zone_risk: pd.DataFrame, edge_zone: pd.DataFrame) -> pd.DataFrame:
    """``edge_risk(e, t) = Σ_z zone_risk(z, t) · share(z, e)``, edge-major (in memory)."""
    edges, hours, m, zr = _edge_risk_parts(zone_risk, edge_zone)
    return _edge_risk_frame(edges.to_numpy(dtype=object), hours, np.asarray(m @ zr))


def write_edge_risk(
    zone_risk: pd.DataFrame,
    edge_zone: pd.DataFrame,
    path: str | Path,
    *,
    rows_per_chunk: int = 4_000_000,
) -> Path:
    """:func:`edge_risk_table` streamed to Parquet in blocks of edges (city nets × months)."""
    edges, hours, m, zr = _edge_risk_parts(zone_risk, edge_zone)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    per = max(1, rows_per_chunk // max(len(hours), 1))
    names = pa.array(edges.to_numpy(dtype=object).astype(str).tolist(), type=pa.string())
    ts_type = pa.timestamp("ns", tz=str(hours.tz))
    hours_ns = hours.tz_convert("UTC").as_unit("ns").asi8
    schema = pa.schema([("edge_id", pa.string()), ("hour_start", ts_type), ("risk", pa.float64())])
    with pq.ParquetWriter(path, schema) as writer:
        for a in range(0, len(edges), per):
            er = np.asarray(m[a : a + per] @ zr)  # [edges in block, T]
            n = er.shape[0]
            idx = pa.array(np.repeat(np.arange(a, a + n, dtype=np.int64), len(hours)))
            table = pa.table(
                {
                    "edge_id": pc.take(names, idx),
                    "hour_start": pa.array(np.tile(hours_ns, n), type=ts_type),
                    "risk": pa.array(er.ravel(), type=pa.float64()),
                },
                schema=schema,
            )
            writer.write_table(table)
    return path


def check_edge_zone(
    edge_zone: pd.DataFrame, *, source: str = "edge_zone", tol: float = 1e-9
) -> None:
    """The contract: shares in [0, 1], each zone's shares sum to 1; all problems at once."""
    problems = []
    bad = edge_zone[(edge_zone["share"] < 0) | (edge_zone["share"] > 1 + tol)]
    if len(bad):
        problems.append(f"{len(bad)} share(s) outside [0, 1], e.g. row {bad.index[0]}")
    sums = edge_zone.groupby("zone_id")["share"].sum()
    off = sums[(sums - 1).abs() > 1e-6]
    if len(off):
        problems.append(f"shares of zone(s) {list(off.index[:3])} sum to {list(off.values[:3])}")
    dup = edge_zone.duplicated(["edge_id", "zone_id"])
    if dup.any():
        problems.append(f"{int(dup.sum())} duplicate (edge_id, zone_id) rows")
    if problems:
        raise RiskTableError(
            f"{source}: " + "; ".join(problems) + " — rebuild it with `patrol data snap`"
        )


def write_table(df: pd.DataFrame, path: str | Path) -> Path:
    """Parquet with the contract's column types (strings, tz-aware timestamps, float64)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_arrow(df), path)
    return path


def _arrow(df: pd.DataFrame) -> pa.Table:
    table = pa.Table.from_pandas(df, preserve_index=False)
    # plain string (not large_string) columns: what every reader expects of "zone_id str"
    schema = pa.schema(
        [
            pa.field(f.name, pa.string()) if pa.types.is_large_string(f.type) else f
            for f in table.schema
        ]
    )
    return table.cast(schema)
