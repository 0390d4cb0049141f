"""The risk tables: columns, dtypes, the window rule, the one writer and the one reader (docs/risk.md).

A scenario's risk is three Parquet tables; whoever makes them (the planted
risk of the synthetic city, the hour-of-week rates, any forecaster) writes
them here, and whoever uses them (the environment, the zone polygons, the
evaluation) reads them here:

- ``zone_risk`` (zone_id, hour_start, risk): expected severity-weighted
  incidents of a zone in the hour starting at ``hour_start`` (tz-aware, local);
- ``edge_zone`` (edge_id, zone_id, share): each edge's share of its zone's
  risk; the shares of a zone sum to 1;
- ``edge_risk`` (edge_id, hour_start, risk) = Σ_z zone_risk(z, t) · share(z, e).

A risk *window* of inclusive local dates covers each of their hours plus
``WINDOW_TAIL_HOURS`` of the next day, so the MIDNIGHT shift (23-07) of the
last date is covered.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import scipy.sparse as sp

from patrol_io.risk_names import COLUMNS, KEYS, RiskTableError
from patrol_io.risk_names import table_path as table_path  # the one writer's callers import it here

WINDOW_TAIL_HOURS = 8


def _arrow_type(column: str, tz: str | None) -> pa.DataType:
    if column.endswith("_id"):
        return pa.string()
    if column == "hour_start":
        return pa.timestamp("ns", tz=tz)
    return pa.float64()


def schema(kind: str, *, tz: str | None = None) -> pa.Schema:
    """The Arrow schema of table ``kind``: string ids, ns timestamps in ``tz``, float64 values."""
    if kind not in COLUMNS:
        msg = f"unknown risk table {kind!r}: one of {sorted(COLUMNS)}"
        raise RiskTableError(msg)
    return pa.schema([(c, _arrow_type(c, tz)) for c in COLUMNS[kind]])


# --------------------------------------------------------------------------- hours


def to_local(ts: str | pd.Timestamp, tz: str) -> pd.Timestamp:
    """``ts`` in ``tz``: localised when naive, converted when aware."""
    t = pd.Timestamp(ts)
    return t.tz_localize(tz) if t.tzinfo is None else t.tz_convert(tz)


def local_hours(start: str | pd.Timestamp, end: str | pd.Timestamp, tz: str) -> pd.DatetimeIndex:
    """Local hour starts in [start, end), tz-aware (23 or 25 hours on DST days)."""
    a = to_local(start, tz).tz_convert("UTC")
    b = to_local(end, tz).tz_convert("UTC")
    return pd.date_range(a, b, freq="h", inclusive="left").tz_convert(tz)


def window_hours(window_start: str, window_end: str, tz: str) -> pd.DatetimeIndex:
    """Hours a risk window covers: its inclusive dates plus WINDOW_TAIL_HOURS of the next day."""
    start = pd.Timestamp(window_start).normalize()
    end = pd.Timestamp(window_end).normalize() + pd.Timedelta(days=1, hours=WINDOW_TAIL_HOURS)
    return local_hours(start, end, tz)


def tile_hours(hours: pd.DatetimeIndex, n: int) -> pd.DatetimeIndex:
    """``hours`` repeated ``n`` times (tz kept): the hour column of a key-major table."""
    utc = hours.tz_convert("UTC").as_unit("ns")
    return pd.DatetimeIndex(np.tile(utc.asi8, n), dtype="datetime64[ns, UTC]").tz_convert(hours.tz)


def hourly_table(
    kind: str, keys: np.ndarray, hours: pd.DatetimeIndex, risk: np.ndarray
) -> pd.DataFrame:
    """``zone_risk`` or ``edge_risk`` rows from ``risk[key, hour]``, key-major."""
    return pd.DataFrame(
        {
            KEYS[kind]: np.repeat(np.asarray(keys, dtype=object), len(hours)).astype(str),
            "hour_start": tile_hours(hours, len(keys)),
            "risk": np.asarray(risk, dtype=float).ravel(),
        }
    )


# --------------------------------------------------------------------------- edge_risk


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


def edge_risk_table(zone_risk: pd.DataFrame, edge_zone: pd.DataFrame) -> pd.DataFrame:
    """``edge_risk(e, t) = Σ_z zone_risk(z, t) · share(z, e)``, edge-major (in memory)."""
    edges, hours, m, zr = _edge_risk_parts(zone_risk, edge_zone)
    return hourly_table("edge_risk", edges.to_numpy(dtype=object), hours, np.asarray(m @ zr))


# --------------------------------------------------------------------------- writing


def write_risk_table(kind: str, df: pd.DataFrame, path: str | Path) -> Path:
    """Write table ``kind`` with the contract's columns and types (string ids, ns timestamps, float64)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_arrow(df, kind), path)
    return path


def write_table(df: pd.DataFrame, path: str | Path) -> Path:
    """A companion table of the risk stage (zones, adjacency, snap) with the same types."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_arrow(df, None), path)
    return path


def _arrow(df: pd.DataFrame, kind: str | None) -> pa.Table:
    if kind is not None:
        missing = [c for c in COLUMNS[kind] if c not in df.columns]
        if missing:
            msg = f"{kind}: columns {missing} missing; the table has {list(df.columns)}"
            raise RiskTableError(msg)
        df = df[list(COLUMNS[kind])]
    table = pa.Table.from_pandas(df, preserve_index=False)
    # plain string (not large_string) columns: what every reader expects of "zone_id str"
    fields = [
        pa.field(f.name, pa.string()) if pa.types.is_large_string(f.type) else f
        for f in table.schema
    ]
    if kind is not None:
        tz = getattr(df["hour_start"].dtype, "tz", None) if "hour_start" in df else None
        fields = list(schema(kind, tz=None if tz is None else str(tz)))
    return table.cast(pa.schema(fields, metadata=table.schema.metadata))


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
    out_schema = schema("edge_risk", tz=str(hours.tz))
    ts_type = out_schema.field("hour_start").type
    hours_ns = hours.tz_convert("UTC").as_unit("ns").asi8
    with pq.ParquetWriter(path, out_schema) as writer:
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
                schema=out_schema,
            )
            writer.write_table(table)
    return path


# --------------------------------------------------------------------------- reading


def read_risk_table(kind: str, path: str | Path) -> pd.DataFrame:
    """Table ``kind`` from ``path``, its columns and values checked (edge_zone: its shares too)."""
    path = Path(path)
    if not path.is_file():
        msg = (
            f"{path}: risk table {kind} missing; run the risk stage (`patrol data risk`, "
            "`patrol forecast export`; make run builds them) or write one (docs/risk.md)"
        )
        raise RiskTableError(msg)
    try:
        df = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for broken files
        msg = f"{path}: not a readable Parquet file ({exc})"
        raise RiskTableError(msg) from exc
    columns = list(COLUMNS[kind])
    missing = [c for c in columns if c not in df.columns]
    if missing:
        msg = f"{path}: missing columns {missing}; expected {columns}"
        raise RiskTableError(msg)
    if "hour_start" in df and not isinstance(df["hour_start"].dtype, pd.DatetimeTZDtype):
        msg = (
            f"{path}: hour_start must be a tz-aware local timestamp (got {df['hour_start'].dtype})"
        )
        raise RiskTableError(msg)
    if kind == "edge_zone":
        check_edge_zone(df, source=str(path))
        return df
    if df["risk"].isna().any() or (df["risk"] < 0).any():
        bad = int(df["risk"].isna().sum() + (df["risk"] < 0).sum())
        msg = f"{path}: {bad} rows have missing or negative risk"
        raise RiskTableError(msg)
    return df
