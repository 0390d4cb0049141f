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
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from forecasting.incidents import severity as sev
from forecasting.incidents.admin_join import (
    PolygonLayer,
    UniquePoints,
    project_distinct,
    unproject,
)
from forecasting.incidents.ingest import dc as dc_src
from forecasting.incidents.ingest import seattle as sea_src
from forecasting.incidents.ingest._errors import IngestError
from forecasting.incidents.ingest._read import RawFile, read_raw
from forecasting.incidents.ingest._times import HOUR_US, NAT, ParsedTimes, hour_table, parse_times
from forecasting.incidents.schema import CORE_FIELDS, QUARANTINE_COLUMNS, TS

# Quarantine reasons, in the order they are checked.
REASONS = (
    "malformed_row",  # wrong number of fields: the raw text is kept
    "duplicate",  # same incident as an earlier row (see _duplicates)
    "missing_id",
    "unknown_offense",
    "missing_time",
    "unparseable_time",
    "implausible_time",
    "missing_coordinates",
    "bad_coordinates",  # not a number, or outside -90..90 / -180..180
    "zero_coordinates",
    "out_of_area",
)

EARLIEST_PLAUSIBLE = np.datetime64("1990-01-01T00:00:00", "us")
DEFAULT_MAX_REPORT_LAG_DAYS = 365.0
OCCURRED_AFTER_REPORT_TOLERANCE_H = 1.0  # clocks of the two fields disagree a little
AREA_TOLERANCE_M = 100.0  # block centroids just outside the boundary still count as inside
DC_WARDS_2022_FROM = pd.Timestamp("2022-01-01", tz=dc_src.TIMEZONE)

CITIES = ("dc", "seattle", "synthetic")


@dataclass
class IngestResult:
    """The incidents, the quarantined rows and the summary of one ingest."""

    incidents: pa.Table
    quarantine: pa.Table
    summary: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)


Columns = dict[str, pa.ChunkedArray]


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


def _np_bool(arr: pa.ChunkedArray | pa.Array, null: bool = False) -> np.ndarray:
    return pc.fill_null(arr, null).to_numpy(zero_copy_only=False).astype(bool)


def _present(arr: pa.ChunkedArray) -> np.ndarray:
    """A non-blank value was given."""
    return _np_bool(pc.greater(pc.utf8_length(pc.utf8_trim_whitespace(arr)), 0))


def _strip_float(arr: pa.ChunkedArray | pa.Array) -> pa.ChunkedArray | pa.Array:
    """'8.0' -> '8', ' 705 ' -> '705'; other text unchanged."""
    return pc.replace_substring_regex(pc.utf8_trim_whitespace(arr), r"^(\d+)\.0+$", r"\1")


def _dictionary(arr: pa.ChunkedArray | pa.Array) -> pa.DictionaryArray:
    """The column as one dictionary array (labels repeat a lot: work on the distinct ones)."""
    d = pc.dictionary_encode(arr)
    return d.combine_chunks() if isinstance(d, pa.ChunkedArray) else d


def _encode(arr: pa.ChunkedArray | pa.Array) -> tuple[np.ndarray, pa.Array]:
    """Codes per row (-1 for null) and the distinct values."""
    d = _dictionary(arr)
    codes = pc.fill_null(d.indices, -1).to_numpy(zero_copy_only=False).astype(np.int64)
    return codes, d.dictionary


def _const(value: str, n: int) -> pa.Array:
    return pa.repeat(pa.scalar(value, pa.string()), n)


def _series(arr: pa.ChunkedArray | pa.Array) -> pd.Series:
    return pd.Series(pd.array(arr, dtype="str"))


class _Quarantine:
    """One reason per row (0 = kept, else 1 + index in REASONS) and its detail text."""

    def __init__(self, n: int) -> None:
        self.reason = np.zeros(n, dtype=np.int8)
        self.detail = np.full(n, None, dtype=object)

    def flag(self, mask: np.ndarray, why: str, what: Any = None) -> None:
        """Reject the rows of ``mask`` not rejected yet; ``what``: detail (or rows -> details)."""
        m = mask & (self.reason == 0)
        self.reason[m] = REASONS.index(why) + 1
        if what is not None and m.any():
            idx = np.flatnonzero(m)
            self.detail[idx] = what(idx) if callable(what) else what

    @property
    def kept(self) -> np.ndarray:
        return self.reason == 0


class _Laps:
    """Wall seconds per stage, for the summary."""

    def __init__(self) -> None:
        self.t0 = self.t = _time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = _time.perf_counter()
        self.laps[name] = round(now - self.t, 3)
        self.t = now


@dataclass
class _Parsed:
    """The time, coordinate and id columns, parsed."""

    occ: ParsedTimes
    rep: ParsedTimes
    lat: np.ndarray
    lon: np.ndarray
    coord_src: np.ndarray
    coord_present: np.ndarray
    coord_bad: np.ndarray
    ids: pa.ChunkedArray
    id_present: np.ndarray
    dup: np.ndarray | None  # None: DC, whose duplicates need the times (see _dc_duplicates)
    time_basis: dict[str, Any]


def _parse(city: str, cols: Columns, files: np.ndarray, raws: list[RawFile], tz: str) -> _Parsed:
    """Times (UTC instants), coordinates and ids, side by side.

    The two time columns and the coordinates are independent: parsed in threads
    (arrow and numpy release the GIL for the heavy parts).
    """
    local_tz = tz if city == "seattle" else None
    with ThreadPoolExecutor(max_workers=3) as pool:
        f_occ = pool.submit(parse_times, cols["occurred"], local_tz=local_tz)
        f_rep = pool.submit(parse_times, cols["reported"], local_tz=local_tz)
        f_xy = pool.submit(_coordinates, city, cols)
        f_ids = pool.submit(_ids, city, cols["id"])
        occ, rep = f_occ.result(), f_rep.result()
        lat, lon, coord_src, coord_present, coord_bad = f_xy.result()
        ids, id_present, dup = f_ids.result()
    time_basis: dict[str, Any] = {}
    if city != "seattle":
        time_basis = _fix_mislabelled_local_times(cols, files, raws, occ, rep, tz)
    return _Parsed(
        occ, rep, lat, lon, coord_src, coord_present, coord_bad, ids, id_present, dup, time_basis
    )


@dataclass
class _Offenses:
    """Each row's offense as a code into the distinct labels, and their severity entries."""

    column: str  # the raw column the labels come from
    codes: np.ndarray  # per row, -1 for null
    norm: list[str | None]  # the distinct labels normalised (DC label / NIBRS code)
    entries: list[Any]  # severity entry per distinct label (None: unknown)
    known: np.ndarray  # per row: the offense is in the severity index

    def per_row(self, attr: str, typ: pa.DataType, rows: np.ndarray) -> pa.Array:
        """An attribute of the severity entry for each of ``rows``."""
        table = pa.array([getattr(e, attr) if e is not None else None for e in self.entries], typ)
        return table.take(pa.array(self.codes[rows]))


def _offenses(city: str, cols: Columns) -> _Offenses:
    """Offenses -> NIBRS -> severity entries, once per distinct label."""
    column = "offense_code" if city == "seattle" else "offense"
    codes, distinct = _encode(cols[column])
    labels = distinct.to_pylist()
    if city == "seattle":
        norm = [None if v is None else sev.normalise_nibrs_code(v) for v in labels]
        nibrs = norm
    else:
        norm = [None if v is None else sev.normalise_dc_label(v) for v in labels]
        nibrs = [None if v is None else sev.DC_OFFENSE_TO_NIBRS.get(v) for v in norm]
    entries = [sev.NIBRS.get(c) if c else None for c in nibrs]
    known = np.array([e is not None for e in entries] + [False])[codes]
    return _Offenses(column, codes, norm, entries, known)


@dataclass
class _TimeChoice:
    """The time of each incident: occurred when present and plausible, else reported."""

    chosen: np.ndarray  # UTC instants (NaT: no plausible time)
    use_occ: np.ndarray
    both: np.ndarray  # both times parsed
    lag: np.ndarray  # reported - occurred (0 where not both)
    occ_in: np.ndarray  # occurred inside the plausible window
    occ_after_rep: np.ndarray
    occ_too_early: np.ndarray


def _choose_times(
    occ: ParsedTimes, rep: ParsedTimes, *, now: np.datetime64 | None, max_report_lag_days: float
) -> _TimeChoice:
    """The rule of docs/incidents.md: occurred when present and plausible, else reported."""
    now = now if now is not None else np.datetime64(pd.Timestamp.now("UTC").tz_localize(None), "us")
    latest = now + np.timedelta64(1, "D")
    max_lag = np.timedelta64(int(max_report_lag_days * 86400e6), "us")
    tol = np.timedelta64(int(OCCURRED_AFTER_REPORT_TOLERANCE_H * 3600e6), "us")

    def in_window(t: np.ndarray) -> np.ndarray:
        return ~np.isnat(t) & (t >= EARLIEST_PLAUSIBLE) & (t <= latest)

    rep_ok = in_window(rep.utc)
    occ_in = in_window(occ.utc)
    both = ~np.isnat(occ.utc) & ~np.isnat(rep.utc)
    lag = np.where(both, rep.utc - occ.utc, np.timedelta64(0, "us"))
    occ_after_rep = both & (lag < -tol)
    occ_too_early = both & (lag > max_lag)
    use_occ = occ_in & ~occ_after_rep & ~occ_too_early
    chosen = np.where(use_occ, occ.utc, np.where(rep_ok, rep.utc, NAT))
    return _TimeChoice(chosen, use_occ, both, lag, occ_in, occ_after_rep, occ_too_early)


def _check_rows(
    q: _Quarantine,
    p: _Parsed,
    off: _Offenses,
    times: _TimeChoice,
    raw_values: Any,
) -> None:
    """Flag rows in the order of REASONS (duplicates first: see ``_dc_duplicates``)."""
    assert p.dup is not None
    q.flag(p.dup, "duplicate")
    q.flag(~p.id_present, "missing_id")
    q.flag(
        ~off.known,
        "unknown_offense",
        lambda i: [f"offense {v!r}" for v in raw_values(off.column, i)],
    )

    def raw_times(i: np.ndarray) -> list[str]:
        o, r = raw_values("occurred", i), raw_values("reported", i)
        return [f"occurred {a!r}, reported {b!r}" for a, b in zip(o, r, strict=True)]

    q.flag(~p.occ.present & ~p.rep.present, "missing_time")
    q.flag(
        (p.occ.unparseable | p.rep.unparseable) & np.isnat(times.chosen),
        "unparseable_time",
        raw_times,
    )
    q.flag(np.isnat(times.chosen), "implausible_time", raw_times)
    q.flag(~p.coord_present, "missing_coordinates")
    q.flag(p.coord_bad, "bad_coordinates")
    q.flag((p.lat == 0) | (p.lon == 0), "zero_coordinates")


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


def _core_columns(
    city: str,
    tz: str,
    cols: Columns,
    raws: list[RawFile],
    files: np.ndarray,
    pos: np.ndarray,
    keep: np.ndarray,
    kmask: pa.Array,
    p: _Parsed,
    off: _Offenses,
    times: _TimeChoice,
) -> dict[str, Any]:
    """The CORE_FIELDS columns of the kept rows."""
    nk = len(keep)
    k_utc = times.chosen[keep]
    hours = local_hours(k_utc, tz)
    shift_code = _shift_of_hours(hours).astype(np.int8)
    k_codes = off.codes[keep]
    source_id = p.ids.filter(kmask).combine_chunks()
    # Seattle ids are unique once duplicates are out; DC CCNs repeat (victims).
    incident_id = _incident_ids(city, source_id, known_unique=city == "seattle")
    file_names = pa.array([str(r.path) for r in raws], pa.string())
    src_rows = np.concatenate([r.source_row.to_numpy() for r in raws]) if raws else np.zeros(0)
    offsets = np.cumsum([0] + [r.table.num_rows for r in raws])
    gpos = offsets[files] + pos
    lag_h = np.where(times.both, times.lag / np.timedelta64(1, "h"), np.nan)[keep]
    if city == "seattle":
        weapon = pa.nulls(nk, pa.string())
        implies = off.per_row("implies_weapon", pa.bool_(), keep).to_numpy(zero_copy_only=False)
        # True where the offense is about a weapon; unknown (null) otherwise.
        weapon_involved = pa.array(implies.astype(bool), mask=~implies.astype(bool))
    else:
        weapon = pc.utf8_upper(pc.utf8_trim_whitespace(cols["method"].filter(kmask)))
        armed = pc.fill_null(pc.is_in(weapon, pa.array(["GUN", "KNIFE"])), False)
        weapon_involved = pc.or_(armed, off.per_row("implies_weapon", pa.bool_(), keep))
    return {
        "incident_id": incident_id,
        "city": _const(city, nk),
        "source_id": source_id,
        "source_file": pa.DictionaryArray.from_arrays(pa.array(files[keep]), file_names).cast(
            pa.string()
        ),
        "source_row": pa.array(src_rows[gpos[keep]], pa.int64()),
        "time": _ts(k_utc),
        "time_source": pa.DictionaryArray.from_arrays(
            pa.array(times.use_occ[keep].astype(np.int8)), pa.array(["reported", "occurred"])
        ).cast(pa.string()),
        "occurred": _ts(p.occ.utc[keep]),
        "reported": _ts(p.rep.utc[keep]),
        "report_lag_h": pa.array(lag_h, pa.float64(), from_pandas=True),
        "timezone": _const(tz, nk),
        "offense": cols["offense"].filter(kmask),
        "offense_code": pa.DictionaryArray.from_arrays(
            pa.array(k_codes, mask=k_codes < 0), pa.array(off.norm, pa.string())
        ).cast(pa.string()),
        "offense_group": off.per_row("group", pa.string(), keep),
        "severity": off.per_row("severity", pa.float64(), keep),
        "is_violent": off.per_row("is_violent", pa.bool_(), keep),
        "is_property": off.per_row("is_property", pa.bool_(), keep),
        "weapon_involved": weapon_involved,
        "weapon": weapon,
        "shift": pa.DictionaryArray.from_arrays(
            pa.array(shift_code), pa.array(["DAY", "EVENING", "MIDNIGHT"])
        ).cast(pa.string()),
        "lat": pa.array(p.lat[keep], pa.float64()),
        "lon": pa.array(p.lon[keep], pa.float64()),
    }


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


_SHIFT_CODES = {"DAY": 0, "EVENING": 1, "MIDNIGHT": 2}
COORD_SOURCES = [
    "none",
    "latlon",
    "xblock_state_plane",
    "xblock_lonlat",
    "x_state_plane",
    "x_lonlat",
]


def _shift_of_hours(hours: np.ndarray) -> np.ndarray:
    return np.where((hours >= 7) & (hours < 15), 0, np.where((hours >= 15) & (hours < 23), 1, 2))


def _fix_mislabelled_local_times(
    cols: Columns,
    files: np.ndarray,
    raws: list[RawFile],
    occ: ParsedTimes,
    rep: ParsedTimes,
    tz: str,
) -> dict[str, Any]:
    """Find DC files whose times are local wall-clock time labelled ``+00``; re-read them as local.

    MPD's SHIFT is the tour (DAY 07-15, EVENING 15-23, MIDNIGHT 23-07, local) in
    which the report was taken, so it tells which reading of REPORT_DAT is right:
    the current exports are UTC (SHIFT agrees with the UTC->local hour for 99.8 %
    of rows), while e.g. the early-2021 export writes local time with a ``+00``
    suffix (SHIFT agrees with the written hour for 99.8 %, with the converted one
    for 41 %). A file is re-read as local time when the written hour agrees with
    SHIFT far better than the converted one; the summary says which files.
    """
    shift = pc.utf8_upper(pc.utf8_trim_whitespace(cols["shift"]))
    src = pd.Series(pd.array(shift, dtype="str")).map(_SHIFT_CODES).to_numpy(dtype=float)
    out: dict[str, Any] = {}
    for i, raw in enumerate(raws):
        rows = np.flatnonzero((files == i) & ~np.isnan(src) & ~np.isnat(rep.utc))
        if len(rows) < 20:
            out[str(raw.path)] = {"basis": "utc", "evidence": "too few rows with SHIFT"}
            continue
        t = pd.DatetimeIndex(rep.utc[rows])
        as_utc = (
            _shift_of_hours(np.asarray(t.tz_localize("UTC").tz_convert(tz).hour)) == src[rows]
        ).mean()
        as_local = (_shift_of_hours(np.asarray(t.hour)) == src[rows]).mean()
        entry: dict[str, Any] = {
            "shift_agreement_if_utc": round(float(as_utc), 4),
            "shift_agreement_if_local": round(float(as_local), 4),
        }
        if as_local >= 0.9 and as_local > as_utc + 0.2:
            entry["basis"] = "local time labelled +00 (re-read as local)"
            sel = np.flatnonzero(files == i)
            for parsed, name in ((occ, "occurred"), (rep, "reported")):
                arr = cols[name].take(pa.array(sel))
                wall = pc.replace_substring_regex(
                    pc.utf8_trim_whitespace(arr), r"\s*([+-]\d\d(:?\d\d)?|Z)$", ""
                )
                again = parse_times(wall, local_tz=tz)
                for f in ("utc", "present", "unparseable", "ambiguous", "nonexistent"):
                    getattr(parsed, f)[sel] = getattr(again, f)
        else:
            entry["basis"] = "utc"
        out[str(raw.path)] = entry
    return out


def _ts(values: np.ndarray) -> pa.Array:
    return pa.array(values.astype("datetime64[us]"), pa.timestamp("us")).cast(TS)


def _coordinates(
    city: str, cols: Columns
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lat, lon (WGS84), where they came from, whether any were given, whether they are bad."""

    def num(name: str) -> tuple[np.ndarray, np.ndarray]:
        try:  # Fast path: every value a plain number or blank (null)
            vals = pc.cast(cols[name], pa.float64())
            present = _np_bool(pc.is_valid(vals))
            return vals.to_numpy(zero_copy_only=False), present
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            pass
        arr = pc.utf8_trim_whitespace(cols[name])
        present = _present(arr)
        try:
            vals = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            vals = pd.to_numeric(_series(arr), errors="coerce").to_numpy(dtype=float)
        return np.where(present, vals, np.nan), present

    lat, plat = num("lat")
    lon, plon = num("lon")
    present = plat & plon
    # Where the coordinates came from, as codes into COORD_SOURCES.
    src = np.where(present, 1, 0).astype(np.int8)
    with np.errstate(invalid="ignore"):
        bad = present & (np.isnan(lat) | np.isnan(lon) | (np.abs(lat) > 90) | (np.abs(lon) > 180))
    if city != "seattle":
        # Fall back to XBLOCK/YBLOCK (state plane), then X/Y (lon/lat or state plane).
        need = ~present | bad | (lat == 0) | (lon == 0)
        for xs, ys in (("xblock", "yblock"), ("x", "y")):
            if not need.any():
                break
            xv, px = num(xs)
            yv, py = num(ys)
            with np.errstate(invalid="ignore"):
                ok = need & px & py & np.isfinite(xv) & np.isfinite(yv) & (xv != 0) & (yv != 0)
            if not ok.any():
                continue
            is_deg = (np.abs(xv) <= 180) & (np.abs(yv) <= 90)
            sel = np.flatnonzero(ok & ~is_deg)
            plon, plat2 = np.full(len(xv), np.nan), np.full(len(xv), np.nan)
            if len(sel):
                plon[sel], plat2[sel] = unproject(xv[sel], yv[sel], dc_src.STATE_PLANE)
            lon = np.where(ok, np.where(is_deg, xv, plon), lon)
            lat = np.where(ok, np.where(is_deg, yv, plat2), lat)
            deg_code = COORD_SOURCES.index(f"{xs}_lonlat")
            plane_code = COORD_SOURCES.index(f"{xs}_state_plane")
            src = np.where(ok, np.where(is_deg, deg_code, plane_code), src).astype(np.int8)
            present = present | ok
            bad = bad & ~ok
            need = need & ~ok
    return lat, lon, src, present, bad


def _ids(city: str, col: pa.ChunkedArray) -> tuple[pa.ChunkedArray, np.ndarray, np.ndarray | None]:
    """The trimmed source ids, whether each is given, and (Seattle) the duplicates.

    Seattle: a row repeating an earlier row's Offense ID is a duplicate. DC's
    rule needs the parsed times (``_dc_duplicates``): None here.
    """
    try:  # Fast path: plain integers (no blanks to trim) or nulls
        as_int: pa.ChunkedArray | None = pc.cast(col, pa.int64())
        ids, present = col, _np_bool(pc.is_valid(as_int))
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        as_int = None
        ids = pc.utf8_trim_whitespace(col)
        present = _np_bool(pc.greater(pc.utf8_length(ids), 0))
    if city != "seattle":
        return ids, present, None
    # Offense IDs are integers: hashing int64 is much cheaper than strings.
    if as_int is not None and as_int.null_count == 0:
        keys = pd.Series(as_int.to_numpy())
    else:
        keys = _series(ids)
    return ids, present, keys.duplicated(keep="first").to_numpy() & present


def _dc_duplicates(
    cols: Columns,
    ids: pa.ChunkedArray,
    present: np.ndarray,
    files: np.ndarray,
    has_object_id: np.ndarray,
    rep: np.ndarray,
) -> np.ndarray:
    """DC rows that repeat an earlier row's incident.

    The same CCN, offense and report time *and* the same occurrence count within
    its file — several rows of one CCN in one file are several victims (MPD
    counts each), while the same row in two files (a yearly file and an offense
    extract) is one incident. Within a file that has row ids (OBJECTID), a row
    identical to an earlier one, id included, is a duplicate too.
    """
    # Integer codes (arrow hashes the strings once) make pandas' group-bys cheap.
    key = pd.DataFrame(
        {
            "file": files,
            "id": _encode(ids)[0],
            "off": _encode(pc.utf8_upper(pc.utf8_trim_whitespace(cols["offense"])))[0],
            "rep": rep.astype("int64"),
        }
    )
    # Not the start time: reduced exports (the 2022 TSV) have none.
    key["k"] = key.groupby(["file", "id", "off", "rep"]).cumcount()
    dup = key.drop(columns="file").duplicated(keep="first").to_numpy().copy()
    if has_object_id.any():
        # Identical rows share file, CCN and OBJECTID: only such rows are compared whole.
        obj = _encode(cols["object_id"])[0]
        same_ids = pd.DataFrame({"file": files, "id": key["id"], "obj": obj})
        maybe = np.flatnonzero(same_ids.duplicated(keep=False).to_numpy() & has_object_id)
        if len(maybe):
            raw = pd.DataFrame({k: _series(v.take(pa.array(maybe))) for k, v in cols.items()})
            raw["file"] = files[maybe]
            same = raw.duplicated(keep="first").to_numpy() & _present(
                cols["object_id"].take(pa.array(maybe))
            )
            dup[maybe[same]] = True
    return dup & present


def _incident_ids(city: str, source_id: pa.Array, *, known_unique: bool = False) -> pa.Array:
    """``<city>:<source id>``, with ``#2``, ``#3``… for further rows of the same id."""
    base = pc.binary_join_element_wise(city, source_id, ":")
    if known_unique or len(pc.unique(source_id)) == len(source_id):
        return base
    s = _series(source_id)
    k = s.groupby(s).cumcount().to_numpy()
    suffix = pa.array(np.where(k == 0, "", "#" + (k + 1).astype(str)).astype(object), pa.string())
    return pc.binary_join_element_wise(base, suffix, "")


class _Labels:
    """Label columns with ``fn`` applied to each distinct value only (labels repeat).

    Memoised per (column, fn): Seattle's beat is a join hint twice and an output
    column once, and is encoded once.
    """

    def __init__(self, cols: Columns) -> None:
        self.cols = cols
        self._memo: dict[tuple[str, str], pa.DictionaryArray] = {}

    def get(self, name: str, fn: Any) -> pa.DictionaryArray:
        key = (name, fn.__name__)
        if key not in self._memo:
            d = _dictionary(self.cols[name])
            self._memo[key] = pa.DictionaryArray.from_arrays(d.indices, fn(d.dictionary))
        return self._memo[key]


def _upper_trim(arr: pa.Array) -> pa.Array:
    return pc.utf8_upper(pc.utf8_trim_whitespace(arr))


def _block_group_geoid(arr: pa.Array) -> pa.Array:
    """The files' '009803 3' (tract, group) -> the polygons' GEOID '110010098033'."""
    return pc.replace_substring_regex(pc.utf8_trim_whitespace(arr), r"^(\d{6}) (\d)$", r"11001\1\2")


def _hint(city: str, name: str, labels: _Labels, rows: np.ndarray) -> pa.DictionaryArray:
    """The row's own label for layer ``name`` (normalised as the polygons' labels are)."""
    if city == "seattle":
        d = labels.get(name, _upper_trim)
    elif name == "block_group":
        d = labels.get(name, _block_group_geoid)
    else:
        src = "ward" if name.startswith("ward") else name
        numeric = name.startswith("ward") or name in dc_src.INTEGER_LIKE
        d = labels.get(src, _strip_float if numeric else pc.utf8_trim_whitespace)
    return pa.DictionaryArray.from_arrays(d.indices.take(pa.array(rows)), d.dictionary)


def local_hours(utc: np.ndarray, tz: str) -> np.ndarray:
    """Local hour of day of UTC instants; the offset is looked up once per distinct UTC hour."""
    us = utc.astype("datetime64[us]").astype(np.int64)
    codes, uniq = hour_table(us)
    local = pd.DatetimeIndex(uniq.astype("datetime64[us]")).tz_localize("UTC")
    offset = local.tz_convert(tz).tz_localize(None).as_unit("us").asi8 - local.as_unit("us").asi8
    return ((us + offset[codes]) // HOUR_US) % 24


def _positions(sub: np.ndarray, rows: np.ndarray, n: int) -> np.ndarray:
    """Index in ``sub`` of each of ``rows`` (rows a subset of sub; both row numbers < n)."""
    at = np.full(n, -1, dtype=np.int64)
    at[sub] = np.arange(len(sub))
    return at[rows]


def _admin_columns(
    city: str,
    cols: Columns,
    labels: _Labels,
    keep: np.ndarray,
    kmask: pa.Array,
    points: UniquePoints,
    utc: np.ndarray,
    layers: dict[str, Any],
    joined: dict[str, Any],
) -> tuple[dict[str, pa.Array], dict[str, Any]]:
    """Joined units (``ward``, ``beat``…) then the row's own fields (``src_…``).

    ``points``: the kept rows' distinct points; ``joined``: layers already joined
    for the area check (index per kept row, stats).
    """
    n = len(keep)
    out: dict[str, Any] = {}
    stats: dict[str, Any] = {}
    none = pa.nulls(n, pa.string())

    def join(name: str, rows: np.ndarray | None = None) -> np.ndarray:
        layer = layers[name]
        if name in joined and rows is None:  # already joined for the area check
            idx, st = joined[name]
            stats[name] = st.as_dict()
            return idx
        sel = keep if rows is None else keep[rows]
        hint = _hint(city, name, labels, sel)
        pts = points if rows is None else points.rows(rows)
        idx, st = layer.assign(pts, hint=hint)
        stats[name] = st.as_dict()
        return idx

    if city == "seattle":
        # The precinct: the beat's, else the MCPP's (one gather from both tables).
        prec_values: list[Any] = []
        prec_idx = np.full(n, -1, dtype=np.int64)
        for name, prec_attr in (("beat", "first_precinct"), ("mcpp", "PRECINCT")):
            if name not in layers:
                out[name] = none
                continue
            idx = join(name)
            out[name] = layers[name].label_of(idx)
            values = list(layers[name].attrs[prec_attr])
            has = np.array([v is not None for v in values] + [False])[idx]  # idx -1: False
            fill = (prec_idx < 0) & has
            prec_idx[fill] = idx[fill] + len(prec_values)
            prec_values += values
        prec_table = pa.array(prec_values, pa.string(), from_pandas=True)
        out["precinct"] = prec_table.take(pa.array(prec_idx, mask=prec_idx < 0))
        upper = ("beat", "mcpp", "precinct", "sector")
        for k in sea_src.SOURCE_ADMIN:
            if k in upper:  # normalised once per distinct value
                d = labels.get(k, _upper_trim)
                out[f"src_{k}"] = d.filter(kmask).cast(pa.string())
            else:
                out[f"src_{k}"] = cols[k].filter(kmask)
        return out, stats
    if city == "dc" and layers:
        new = utc >= np.datetime64(DC_WARDS_2022_FROM.tz_convert("UTC").tz_localize(None), "us")
        ward = np.full(n, None, dtype=object)
        for ver, mask in (("2022", new), ("2012", ~new)):
            if mask.any():
                rows = np.flatnonzero(mask)
                idx = join(f"ward_{ver}", rows)
                ward[rows] = layers[f"ward_{ver}"].label_of(idx).to_numpy(zero_copy_only=False)
        out["ward"] = pa.array(ward, pa.string())
        out["ward_version"] = pa.DictionaryArray.from_arrays(
            pa.array(new.astype(np.int8)), pa.array(["2012", "2022"])
        ).cast(pa.string())
        for name in ("psa", "district", "neighborhood_cluster", "block_group"):
            out[name] = layers[name].label_of(join(name))
    else:
        for name in ("ward", "ward_version", "psa", "district", "neighborhood_cluster"):
            out[name] = none
        out["block_group"] = none
    for k in dc_src.SOURCE_ADMIN:
        col = cols[k].filter(kmask)
        out[f"src_{k}"] = (
            _strip_float(col) if k in dc_src.INTEGER_LIKE else pc.utf8_trim_whitespace(col)
        )
    return out, stats


def _quarantine_table(raws: list[RawFile], reason: np.ndarray, detail: np.ndarray) -> pa.Table:
    """The rejected rows as in their file (strings) plus source_file, source_row, reason, detail.

    ``reason`` (0 kept, else 1 + index in REASONS) and ``detail`` run over the
    files' rows in order, file after file.
    """
    parts = []
    names = np.array([None, *REASONS], dtype=object)
    end = np.cumsum([r.table.num_rows for r in raws])
    for raw, stop in zip(raws, end, strict=True):
        start = stop - raw.table.num_rows
        rejected = reason[start:stop] != 0
        if rejected.any():
            mask = pa.array(rejected)
            sel = np.flatnonzero(rejected) + start
            t = raw.table.filter(mask)  # chunk by chunk: no concatenation as take would
            extra = {
                "source_file": pa.repeat(pa.scalar(str(raw.path)), len(sel)),
                "source_row": raw.source_row.filter(mask),
                "reason": pa.array(names[reason[sel]], pa.string()),
                "detail": pa.array(detail[sel], pa.string(), from_pandas=True),
            }
            parts.append(_with_meta(t, extra))
        if raw.bad_rows:
            t = pa.table(
                {
                    "raw_text": pa.array(
                        [txt for _, txt in raw.bad_rows], pa.string(), from_pandas=True
                    )
                }
            )
            extra = {
                "source_file": pa.array(
                    [str(raw.path)] * len(raw.bad_rows), pa.string(), from_pandas=True
                ),
                "source_row": pa.array([r for r, _ in raw.bad_rows], pa.int64()),
                "reason": pa.array(
                    ["malformed_row"] * len(raw.bad_rows), pa.string(), from_pandas=True
                ),
                "detail": pa.array(
                    [f"expected {len(raw.columns)} fields" for _ in raw.bad_rows], pa.string()
                ),
            }
            parts.append(_with_meta(t, extra))
    if not parts:
        return pa.table(
            {
                c: pa.array([], pa.int64() if c == "source_row" else pa.string())
                for c in QUARANTINE_COLUMNS
            }
        )
    return pa.concat_tables(parts, promote_options="permissive")


def _with_meta(t: pa.Table, extra: dict[str, pa.Array]) -> pa.Table:
    t = t.drop_columns([c for c in extra if c in t.column_names])
    for j, (name, arr) in enumerate(extra.items()):
        t = t.add_column(j, name, arr)
    return t
