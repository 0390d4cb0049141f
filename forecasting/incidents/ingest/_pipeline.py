"""The steps every city shares: stage files, parse, check, dedupe, join, assemble.

Each rejected row gets exactly one reason (the first that applies, in the
order of ``REASONS``), so rows read = rows kept + rows quarantined, always.
"""

from __future__ import annotations

import time as _time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from forecasting.incidents.admin_join import (
    PolygonLayer,
    UniquePoints,
    project_distinct,
)
from forecasting.incidents.ingest import dc as dc_src
from forecasting.incidents.ingest import seattle as sea_src
from forecasting.incidents.ingest._arrow import Columns
from forecasting.incidents.ingest._assemble import (
    _admin_columns,
    _core_columns,
    _hint,
    _Labels,
    _positions,
)
from forecasting.incidents.ingest._errors import IngestError
from forecasting.incidents.ingest._parse import (
    COORD_SOURCES,
    DEFAULT_MAX_REPORT_LAG_DAYS,
    _choose_times,
    _dc_duplicates,
    _offenses,
    _parse,
    _Parsed,
    _TimeChoice,
)
from forecasting.incidents.ingest._quarantine import (
    REASONS,
    _check_rows,
    _Quarantine,
    _quarantine_table,
)
from forecasting.incidents.ingest._read import RawFile, read_raw
from forecasting.incidents.schema import CORE_FIELDS

AREA_TOLERANCE_M = 100.0  # block centroids just outside the boundary still count as inside


CITIES = ("dc", "seattle", "synthetic")


@dataclass
class IngestResult:
    """The incidents, the quarantined rows and the summary of one ingest."""

    incidents: pa.Table
    quarantine: pa.Table
    summary: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)


def _stage(city: str, raws: list[RawFile]) -> tuple[Columns, np.ndarray, np.ndarray, np.ndarray]:
    """Canonical name -> the files' column (chunked, zero-copy), plus file no., position, has-id."""
    schema = sea_src.SCHEMA if city == "seattle" else dc_src.SCHEMA
    chunks: dict[str, list[pa.Array]] = {name: [] for name in schema.aliases}
    has_id = []
    for raw in raws:
        mapping = schema.resolve(raw.path, raw.columns)
        n = raw.table.num_rows
        for name in schema.aliases:
            if name in mapping:
                chunks[name].extend(raw.table.column(mapping[name]).chunks)
            else:
                chunks[name].append(pa.nulls(n, pa.string()))
        has_id.append(np.full(n, "object_id" in mapping))
    cols = {k: pa.chunked_array(v, pa.string()) for k, v in chunks.items()}
    files = np.concatenate([np.full(r.table.num_rows, i, np.int32) for i, r in enumerate(raws)])
    pos = np.concatenate([np.arange(r.table.num_rows, dtype=np.int64) for r in raws])
    return cols, files, pos, np.concatenate(has_id) if has_id else np.zeros(0, bool)


class _Laps:
    """Wall seconds per stage, for the summary."""

    def __init__(self) -> None:
        self.t0 = self.t = _time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = _time.perf_counter()
        self.laps[name] = round(now - self.t, 3)
        self.t = now


def _check_area(
    q: _Quarantine,
    city: str,
    p: _Parsed,
    labels: _Labels,
    *,
    area: PolygonLayer | str | None,
    layers: dict[str, Any],
    crs: str,
) -> tuple[np.ndarray, UniquePoints, dict[str, tuple[np.ndarray, Any]]]:
    """Flag rows outside the area; (candidate rows, their distinct points, layers joined)."""
    n = len(q.reason)
    cand = np.flatnonzero(q.kept)
    cand_points = project_distinct(p.lon[cand], p.lat[cand], crs)
    joined: dict[str, tuple[np.ndarray, Any]] = {}  # layer -> (index per candidate row, stats)
    if area is not None:
        inside = np.zeros(n, dtype=bool)
        if isinstance(area, str):  # the area is a join layer's (e.g. Seattle's beats)
            layer = layers[area]
            hint = _hint(city, area, labels, cand)
            idx, st = layer.assign(cand_points, hint=hint)
            joined[area] = (idx, st)
            where = f"more than {layer.snap_m:g} m from any {area}"
        else:
            idx, _ = area.assign(cand_points)
            where = f"more than {area.snap_m:g} m outside {area.name}"
        inside[cand] = idx >= 0
        q.flag(~inside, "out_of_area", where)
    return cand, cand_points, joined


def _summary(
    city: str,
    tz: str,
    raws: list[RawFile],
    incidents: pa.Table,
    quarantine: pa.Table,
    q: _Quarantine,
    keep: np.ndarray,
    p: _Parsed,
    times: _TimeChoice,
    admin_stats: dict[str, Any],
    max_report_lag_days: float,
    clock: _Laps,
) -> dict[str, Any]:
    """What the ingest did, counted: rows read = rows kept + rows quarantined, by reason."""
    nk = len(keep)
    rows_read = sum(r.n_rows for r in raws)
    counts = np.bincount(q.reason, minlength=len(REASONS) + 1)
    by_reason = {r: int(counts[i + 1]) for i, r in enumerate(REASONS)}
    by_reason["malformed_row"] = sum(len(r.bad_rows) for r in raws)
    src_counts = np.bincount(p.coord_src[keep], minlength=len(COORD_SOURCES))
    occ, rep, use_occ = p.occ, p.rep, times.use_occ
    summary: dict[str, Any] = {
        "city": city,
        "timezone": tz,
        "files": [
            {
                "path": str(r.path),
                "rows": r.n_rows,
                "delimiter": r.delimiter,
                "columns": len(r.columns),
            }
            for r in raws
        ],
        "rows_read": rows_read,
        "rows_kept": int(incidents.num_rows),
        "rows_quarantined": int(quarantine.num_rows),
        "quarantined_by_reason": {k: v for k, v in by_reason.items() if v},
        "time_source": {
            "occurred": int(use_occ[keep].sum()),
            "reported": int(nk - use_occ[keep].sum()),
        },
        "occurred_rejected": {
            "after_reported": int(times.occ_after_rep[keep].sum()),
            "lag_over_max": int(times.occ_too_early[keep].sum()),
            "outside_window": int((occ.present & ~times.occ_in & ~np.isnat(occ.utc))[keep].sum()),
            "unparseable": int(occ.unparseable[keep].sum()),
        },
        "dst": {
            "ambiguous_occurred": int(occ.ambiguous[keep].sum()),
            "ambiguous_reported": int(rep.ambiguous[keep].sum()),
            "nonexistent_occurred": int(occ.nonexistent[keep].sum()),
            "nonexistent_reported": int(rep.nonexistent[keep].sum()),
            "rule": "repeated hour -> earlier (daylight) instant; skipped hour -> +1 h",
        },
        "time_basis": p.time_basis,
        "coordinate_source": {
            k: int(v) for k, v in zip(COORD_SOURCES, src_counts, strict=True) if v
        },
        "admin_join": admin_stats,
        "max_report_lag_days": max_report_lag_days,
        "seconds": round(_time.perf_counter() - clock.t0, 3),
        "stage_seconds": clock.laps,
    }
    if rows_read != summary["rows_kept"] + summary["rows_quarantined"]:  # pragma: no cover
        msg = (
            f"internal error: {rows_read} rows read but {summary['rows_kept']} kept + "
            f"{summary['rows_quarantined']} quarantined"
        )
        raise IngestError(msg)
    return summary


def ingest_frames(
    city: str,
    inputs: list[Path],
    *,
    layers: dict[str, Any],
    area: PolygonLayer | str | None,
    crs: str,
    max_report_lag_days: float = DEFAULT_MAX_REPORT_LAG_DAYS,
    now: np.datetime64 | None = None,
) -> IngestResult:
    """Read, parse, check, join and assemble ``inputs``, stage by stage (each timed).

    ``area``: a polygon layer for the out-of-area check, or the name of one of ``layers``.
    """
    clock = _Laps()
    if city not in CITIES:
        msg = f"unknown city {city!r}: choose one of {CITIES}"
        raise IngestError(msg)
    tz = sea_src.TIMEZONE if city == "seattle" else dc_src.TIMEZONE
    # Two files at a time: one is inflated while the other is parsed.
    with ThreadPoolExecutor(max_workers=2) as pool:
        raws = list(pool.map(read_raw, inputs))
    cols, files, pos, has_object_id = _stage(city, raws)
    q = _Quarantine(len(files))

    def raw_values(name: str, idx: np.ndarray) -> list[Any]:
        return cols[name].take(pa.array(idx)).to_pylist()

    clock.lap("read")
    parsed = _parse(city, cols, files, raws, tz)
    clock.lap("times")
    off = _offenses(city, cols)
    clock.lap("offenses_coordinates")
    if parsed.dup is None:
        parsed.dup = _dc_duplicates(
            cols, parsed.ids, parsed.id_present, files, has_object_id, parsed.rep.utc
        )
    times = _choose_times(parsed.occ, parsed.rep, now=now, max_report_lag_days=max_report_lag_days)
    _check_rows(q, parsed, off, times, raw_values)
    clock.lap("checks")
    label_cols = _Labels(cols)
    cand, cand_points, joined = _check_area(
        q, city, parsed, label_cols, area=area, layers=layers, crs=crs
    )
    clock.lap("area")
    keep_mask = q.kept
    keep = np.flatnonzero(keep_mask)
    kmask = pa.array(keep_mask)
    in_cand = _positions(cand, keep, len(q.reason))  # keep is a subset of cand
    keep_points = cand_points.rows(in_cand)
    # The joins and the quarantine run beside the assembly of the core columns
    # (arrow, numpy and shapely release the GIL for their heavy parts).
    pool = ThreadPoolExecutor(max_workers=2)
    joined = {k: (idx[in_cand], st) for k, (idx, st) in joined.items()}
    f_admin = pool.submit(
        _admin_columns,
        city,
        cols,
        label_cols,
        keep,
        kmask,
        keep_points,
        times.chosen[keep],
        layers,
        joined,
    )
    f_quarantine = pool.submit(_quarantine_table, raws, q.reason, q.detail)
    pool.shutdown(wait=False)
    core = _core_columns(city, tz, cols, raws, files, pos, keep, kmask, parsed, off, times)
    schema_fields = list(CORE_FIELDS)
    arrays: list[Any] = [core[f.name] for f in schema_fields]
    clock.lap("assemble")
    admin, admin_stats = f_admin.result()
    for name, values in admin.items():
        schema_fields.append(pa.field(name, pa.string()))
        arrays.append(values)
    incidents = pa.Table.from_arrays(arrays, schema=pa.schema(schema_fields))
    clock.lap("admin_join")  # what it took beyond the assembly it ran beside
    quarantine = f_quarantine.result()
    clock.lap("quarantine")
    summary = _summary(
        city, tz, raws, incidents, quarantine, q, keep, parsed, times, admin_stats,
        max_report_lag_days, clock,
    )  # fmt: skip
    return IngestResult(incidents, quarantine, summary)
