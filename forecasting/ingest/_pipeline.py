"""The steps every city shares: stage files, parse, check, dedupe, join, assemble.

Each rejected row gets exactly one reason (the first that applies, in the
order of ``REASONS``), so rows read = rows kept + rows quarantined, always.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from forecasting import severity as sev
from forecasting.admin_join import PolygonLayer, project, unique_points, unproject
from forecasting.ingest import dc as dc_src
from forecasting.ingest import seattle as sea_src
from forecasting.ingest._errors import IngestError
from forecasting.ingest._read import RawFile, read_raw
from forecasting.ingest._times import NAT, parse_times
from forecasting.schema import CORE_FIELDS, QUARANTINE_COLUMNS, TS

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


def _stage(city: str, raw: RawFile, file_no: int) -> pd.DataFrame:
    """The file's columns under canonical names (arrow-backed strings), one row per parsed row."""
    schema = sea_src.SCHEMA if city == "seattle" else dc_src.SCHEMA
    mapping = schema.resolve(raw.path, raw.columns)
    n = raw.table.num_rows
    data: dict[str, Any] = {}
    empty = pa.nulls(n, pa.string())
    for name in schema.aliases:
        col = raw.table.column(mapping[name]).combine_chunks() if name in mapping else empty
        data[name] = pd.Series(pd.array(col, dtype="str"))
    df = pd.DataFrame(data)
    df["_file"] = np.int32(file_no)
    df["_pos"] = np.arange(n, dtype=np.int64)
    df["_has_object_id"] = "object_id" in mapping
    return df


def _arrow(s: pd.Series) -> pa.Array:
    """An arrow-backed string Series as an arrow array (no Python objects)."""
    arr = pa.array(s, pa.string(), from_pandas=True)
    return arr.combine_chunks() if isinstance(arr, pa.ChunkedArray) else arr


def _strip_float(arr: pa.Array) -> pa.Array:
    """'8.0' -> '8', ' 705 ' -> '705'; other text unchanged."""
    return pc.replace_substring_regex(pc.utf8_trim_whitespace(arr), r"^(\d+)\.0+$", r"\1")


def _factor(values: pd.Series, fn: Any) -> tuple[np.ndarray, list[Any]]:
    """Distinct values and ``fn`` of each: (codes per row, -1 for null; mapped uniques)."""
    codes, uniques = pd.factorize(values, use_na_sentinel=True)
    return codes, [fn(u) for u in uniques]


def _const(value: str, n: int) -> pa.Array:
    return pa.array([value], pa.string()).take(pa.array(np.zeros(n, dtype=np.int32)))


def _read_all(inputs: list[Path]) -> list[RawFile]:
    """Read the files concurrently (gzip inflation is single-threaded per file)."""
    if len(inputs) == 1:
        return [read_raw(inputs[0])]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=min(4, len(inputs))) as pool:
        return list(pool.map(read_raw, inputs))


def ingest_frames(
    city: str,
    inputs: list[Path],
    *,
    layers: dict[str, Any],
    area: PolygonLayer | None,
    crs: str,
    max_report_lag_days: float = DEFAULT_MAX_REPORT_LAG_DAYS,
    now: np.datetime64 | None = None,
) -> IngestResult:
    t0 = _time.perf_counter()
    if city not in CITIES:
        msg = f"unknown city {city!r}: choose one of {CITIES}"
        raise IngestError(msg)
    tz = sea_src.TIMEZONE if city == "seattle" else dc_src.TIMEZONE
    raws = _read_all(inputs)
    frames = [_stage(city, raw, i) for i, raw in enumerate(raws)]
    df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    n = len(df)
    reason = np.full(n, None, dtype=object)
    detail = np.full(n, None, dtype=object)

    def flag(mask: np.ndarray, why: str, what: Any = None) -> None:
        m = mask & (reason == None)  # noqa: E711 - elementwise on an object array
        reason[m] = why
        if what is not None and m.any():
            idx = np.flatnonzero(m)
            detail[idx] = what(idx) if callable(what) else what

    # Times (UTC instants).
    local_tz = tz if city == "seattle" else None
    occ = parse_times(_arrow(df["occurred"]), local_tz=local_tz)
    rep = parse_times(_arrow(df["reported"]), local_tz=local_tz)
    # Offenses -> NIBRS -> severity table entries, computed once per distinct label.
    raw_off = df["offense_code"] if city == "seattle" else df["offense"]
    if city == "seattle":
        codes, norm = _factor(raw_off, sev.normalise_nibrs_code)
        nibrs = norm
    else:
        codes, norm = _factor(raw_off, sev.normalise_dc_label)
        nibrs = [sev.DC_OFFENSE_TO_NIBRS.get(v) for v in norm]
    entries = [sev.NIBRS.get(c) if c else None for c in nibrs] + [None]
    known_u = np.array([e is not None for e in entries])
    known = known_u[codes]
    # Coordinates.
    lat, lon, coord_src, coord_present, coord_bad = _coordinates(city, df)

    ids = pc.utf8_trim_whitespace(_arrow(df["id"]))
    ids_s = pd.Series(pd.array(ids, dtype="str"))
    flag(_duplicates(city, df, ids_s, occ.utc, rep.utc), "duplicate")
    flag(ids_s.isna().to_numpy() | (ids_s == "").fillna(True).to_numpy(), "missing_id")
    raw_off_np = raw_off
    flag(~known, "unknown_offense", lambda i: [f"offense {v!r}" for v in raw_off_np.iloc[i]])
    # The time of the incident (DESIGN.md): occurred when present and plausible, else reported.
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

    def raw_times(i: np.ndarray) -> list[str]:
        o, r = df["occurred"].iloc[i], df["reported"].iloc[i]
        return [f"occurred {a!r}, reported {b!r}" for a, b in zip(o, r, strict=True)]

    flag(~occ.present & ~rep.present, "missing_time")
    flag((occ.unparseable | rep.unparseable) & np.isnat(chosen), "unparseable_time", raw_times)
    flag(np.isnat(chosen), "implausible_time", raw_times)
    flag(~coord_present, "missing_coordinates")
    flag(coord_bad, "bad_coordinates")
    flag((lat == 0) | (lon == 0), "zero_coordinates")
    cand = np.flatnonzero(reason == None)  # noqa: E711
    x = np.zeros(n)
    y = np.zeros(n)
    x[cand], y[cand] = project(lon[cand], lat[cand], crs)
    if area is not None:
        inside = np.zeros(n, dtype=bool)
        idx, _ = area.assign(x[cand], y[cand])
        inside[cand] = idx >= 0
        flag(~inside, "out_of_area", f"more than {area.snap_m:g} m outside {area.name}")
    keep = np.flatnonzero(reason == None)  # noqa: E711
    keep_pa = pa.array(keep)
    nk = len(keep)

    # Assemble kept rows.
    k_utc = chosen[keep]
    local = pd.DatetimeIndex(k_utc).tz_localize("UTC").tz_convert(tz)
    hours = np.asarray(local.hour)
    shift_code = np.where(
        (hours >= 7) & (hours < 15), 0, np.where((hours >= 15) & (hours < 23), 1, 2)
    )
    shift = pa.array(["DAY", "EVENING", "MIDNIGHT"]).take(pa.array(shift_code))
    k_codes = codes[keep]
    u_entry = [e for e in entries[:-1]]

    def per_offense(attr: str, typ: pa.DataType) -> pa.Array:
        table = pa.array([getattr(e, attr) if e is not None else None for e in u_entry], typ)
        return table.take(pa.array(k_codes))

    source_id = ids.take(keep_pa)
    incident_id = _incident_ids(city, source_id)
    file_names = pa.array([str(r.path) for r in raws], pa.string())
    src_rows = np.concatenate([r.source_row.to_numpy() for r in raws])
    offsets = np.cumsum([0] + [r.table.num_rows for r in raws])
    gpos = offsets[df["_file"].to_numpy()] + df["_pos"].to_numpy()
    lag_h = np.where(both, lag / np.timedelta64(1, "h"), np.nan)[keep]
    if city == "seattle":
        weapon = pa.nulls(nk, pa.string())
        implies = per_offense("implies_weapon", pa.bool_()).to_numpy(zero_copy_only=False)
        weapon_involved = pa.array(np.where(implies, True, None), pa.bool_(), from_pandas=True)
    else:
        weapon = pc.utf8_upper(pc.utf8_trim_whitespace(_arrow(df["method"]).take(keep_pa)))
        armed = pc.fill_null(pc.is_in(weapon, pa.array(["GUN", "KNIFE"])), False)
        weapon_involved = pc.or_(armed, per_offense("implies_weapon", pa.bool_()))
    core = {
        "incident_id": incident_id,
        "city": _const(city, nk),
        "source_id": source_id,
        "source_file": file_names.take(pa.array(df["_file"].to_numpy()[keep])),
        "source_row": pa.array(src_rows[gpos[keep]], pa.int64()),
        "time": _ts(k_utc),
        "time_source": pa.array(["reported", "occurred"]).take(
            pa.array(use_occ[keep].astype(np.int8))
        ),
        "occurred": _ts(occ.utc[keep]),
        "reported": _ts(rep.utc[keep]),
        "report_lag_h": pa.array(lag_h, pa.float64(), from_pandas=True),
        "timezone": _const(tz, nk),
        "offense": _arrow(df["offense"]).take(keep_pa),
        "offense_code": pa.array(norm, pa.string()).take(pa.array(k_codes)),
        "offense_group": per_offense("group", pa.string()),
        "severity": per_offense("severity", pa.float64()),
        "is_violent": per_offense("is_violent", pa.bool_()),
        "is_property": per_offense("is_property", pa.bool_()),
        "weapon_involved": weapon_involved,
        "weapon": weapon,
        "shift": shift,
        "lat": pa.array(lat[keep], pa.float64()),
        "lon": pa.array(lon[keep], pa.float64()),
    }
    schema_fields = list(CORE_FIELDS)
    arrays = [core[f.name] for f in schema_fields]
    kept = df.iloc[keep].reset_index(drop=True)
    admin, admin_stats = _admin_columns(city, kept, x[keep], y[keep], local, layers)
    for name, values in admin.items():
        schema_fields.append(pa.field(name, pa.string()))
        arrays.append(values)
    incidents = pa.Table.from_arrays(arrays, schema=pa.schema(schema_fields))

    quarantine = _quarantine_table(raws, df, reason, detail)
    rows_read = sum(r.n_rows for r in raws)
    by_reason = {r: 0 for r in REASONS}
    rej = reason[reason != None].astype(str)  # noqa: E711
    for r, c in zip(*np.unique(rej, return_counts=True), strict=True):
        by_reason[str(r)] = int(c)
    by_reason["malformed_row"] = sum(len(r.bad_rows) for r in raws)
    src_names, src_counts = np.unique(coord_src[keep].astype(str), return_counts=True)
    summary = {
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
            "after_reported": int(occ_after_rep[keep].sum()),
            "lag_over_max": int(occ_too_early[keep].sum()),
            "outside_window": int((occ.present & ~occ_in & ~np.isnat(occ.utc))[keep].sum()),
            "unparseable": int(occ.unparseable[keep].sum()),
        },
        "dst": {
            "ambiguous_occurred": int(occ.ambiguous[keep].sum()),
            "ambiguous_reported": int(rep.ambiguous[keep].sum()),
            "nonexistent_occurred": int(occ.nonexistent[keep].sum()),
            "nonexistent_reported": int(rep.nonexistent[keep].sum()),
            "rule": "repeated hour -> earlier (daylight) instant; skipped hour -> +1 h",
        },
        "coordinate_source": {str(k): int(v) for k, v in zip(src_names, src_counts, strict=True)},
        "admin_join": admin_stats,
        "max_report_lag_days": max_report_lag_days,
        "seconds": round(_time.perf_counter() - t0, 3),
    }
    if rows_read != summary["rows_kept"] + summary["rows_quarantined"]:  # pragma: no cover
        msg = (
            f"internal error: {rows_read} rows read but {summary['rows_kept']} kept + "
            f"{summary['rows_quarantined']} quarantined"
        )
        raise IngestError(msg)
    return IngestResult(incidents, quarantine, summary)


def _ts(values: np.ndarray) -> pa.Array:
    return pa.array(values.astype("datetime64[us]"), pa.timestamp("us")).cast(TS)


def _coordinates(
    city: str, df: pd.DataFrame
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lat, lon (WGS84), where they came from, whether any were given, whether they are bad."""

    def num(name: str) -> tuple[np.ndarray, np.ndarray]:
        arr = pc.utf8_trim_whitespace(_arrow(df[name]))
        present = pc.fill_null(pc.greater(pc.utf8_length(arr), 0), False)
        present_np = present.to_numpy(zero_copy_only=False)
        try:
            vals = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            vals = pd.to_numeric(pd.Series(arr.to_pandas()), errors="coerce").to_numpy(dtype=float)
        return np.where(present_np, vals, np.nan), present_np

    lat, plat = num("lat")
    lon, plon = num("lon")
    present = plat & plon
    src = np.where(present, "latlon", None).astype(object)
    bad = present & (np.isnan(lat) | np.isnan(lon) | (np.abs(lat) > 90) | (np.abs(lon) > 180))
    if city != "seattle":
        # Fall back to XBLOCK/YBLOCK (state plane), then X/Y (lon/lat or state plane).
        need = ~present | bad | (lat == 0) | (lon == 0)
        if need.any():
            for xs, ys in (("xblock", "yblock"), ("x", "y")):
                xv, px = num(xs)
                yv, py = num(ys)
                ok = need & px & py & ~np.isnan(xv) & ~np.isnan(yv) & (xv != 0) & (yv != 0)
                if not ok.any():
                    continue
                is_deg = (np.abs(xv) <= 180) & (np.abs(yv) <= 90)
                plon, plat2 = unproject(
                    np.where(is_deg, 0, xv), np.where(is_deg, 0, yv), dc_src.STATE_PLANE
                )
                lon = np.where(ok, np.where(is_deg, xv, plon), lon)
                lat = np.where(ok, np.where(is_deg, yv, plat2), lat)
                src = np.where(ok, np.where(is_deg, f"{xs}_lonlat", f"{xs}_state_plane"), src)
                present = present | ok
                bad = bad & ~ok
                need = need & ~ok
    return lat, lon, src, present, bad


def _duplicates(
    city: str, df: pd.DataFrame, ids: pd.Series, occ: np.ndarray, rep: np.ndarray
) -> np.ndarray:
    """Rows that repeat an earlier row's incident.

    Seattle: the same Offense ID. DC: the same CCN, offense, report and start
    time *and* the same occurrence count within its file — several rows of one
    CCN in one file are several victims (MPD counts each), while the same row in
    two files (a yearly file and an offense extract) is one incident. Within a
    file that has row ids (OBJECTID), a row identical to an earlier one, id
    included, is a duplicate too.
    """
    if city == "seattle":
        return ids.duplicated(keep="first").to_numpy() & ids.notna().to_numpy()
    key = pd.DataFrame(
        {
            "id": ids,
            "off": df["offense"].str.strip().str.upper(),
            "rep": rep.astype("int64"),
            "occ": occ.astype("int64"),
        }
    )
    key["k"] = key.groupby(
        [df["_file"], key["id"], key["off"], key["rep"], key["occ"]], dropna=False
    ).cumcount()
    dup = key.duplicated(keep="first").to_numpy().copy()
    if df["_has_object_id"].any():
        cols = [c for c in df.columns if not c.startswith("_")]
        same = (
            df[cols + ["_file"]].duplicated(keep="first").to_numpy()
            & df["_has_object_id"].to_numpy()
        )
        same &= df["object_id"].notna().to_numpy()
        dup |= same
    return dup & ids.notna().to_numpy()


def _incident_ids(city: str, source_id: pa.Array) -> pa.Array:
    """``<city>:<source id>``, with ``#2``, ``#3``… for further rows of the same id."""
    base = pc.binary_join_element_wise(city, source_id, ":")
    s = pd.Series(pd.array(source_id, dtype="str"))
    if s.is_unique:
        return base
    k = s.groupby(s).cumcount().to_numpy()
    suffix = pa.array(np.where(k == 0, "", "#" + (k + 1).astype(str)).astype(object), pa.string())
    return pc.binary_join_element_wise(base, suffix, "")


def _admin_columns(
    city: str,
    kept: pd.DataFrame,
    x: np.ndarray,
    y: np.ndarray,
    local: pd.DatetimeIndex,
    layers: dict[str, Any],
) -> tuple[dict[str, pa.Array], dict[str, Any]]:
    """Joined units (``ward``, ``beat``…) then the row's own fields (``src_…``)."""
    n = len(kept)
    cols: dict[str, pa.Array] = {}
    stats: dict[str, Any] = {}
    none = pa.nulls(n, pa.string())
    points = unique_points(x, y) if layers and n else None
    if city == "seattle":
        upper = ("beat", "mcpp", "precinct", "sector")
        src = {
            k: pc.utf8_upper(pc.utf8_trim_whitespace(_arrow(kept[k])))
            if k in upper
            else _arrow(kept[k])
            for k in sea_src.SOURCE_ADMIN
        }
        precincts = []
        for name, prec_attr in (("beat", "first_precinct"), ("mcpp", "PRECINCT")):
            layer = layers.get(name)
            if layer is None:
                cols[name] = none
                continue
            hint = pd.Series(pd.array(src[name], dtype="str"))
            idx, st = layer.assign(x, y, hint=hint, points=points)
            cols[name] = layer.label_of(idx)
            precincts.append(layer.label_of(idx, prec_attr))
            stats[name] = st.as_dict()
        cols["precinct"] = pc.coalesce(*precincts) if precincts else none
        for k in sea_src.SOURCE_ADMIN:
            cols[f"src_{k}"] = src[k]
        return cols, stats
    src = {}
    for k in dc_src.SOURCE_ADMIN:
        arr = _arrow(kept[k])
        src[k] = _strip_float(arr) if k in dc_src.INTEGER_LIKE else pc.utf8_trim_whitespace(arr)
    bg_hint = pc.replace_substring_regex(src["block_group"], r"^(\d{6}) (\d)$", r"11001\1\2")
    if city == "dc" and layers:
        new = np.asarray(local >= DC_WARDS_2022_FROM)
        ward = np.full(n, -1, dtype=np.int64)
        ward_hint = pd.Series(pd.array(src["ward"], dtype="str"))
        labels = {}
        for ver, mask in (("2022", new), ("2012", ~new)):
            layer = layers[f"ward_{ver}"]
            if mask.any():
                sel = np.flatnonzero(mask)
                idx, st = layer.assign(
                    x[sel], y[sel], hint=ward_hint.iloc[sel].reset_index(drop=True)
                )
                labels[ver] = layer.label_of(idx).to_numpy(zero_copy_only=False)
                stats[f"ward_{ver}"] = st.as_dict()
        ward_lab = np.full(n, None, dtype=object)
        for ver, mask in (("2022", new), ("2012", ~new)):
            if ver in labels:
                ward_lab[mask] = labels[ver]
        del ward
        cols["ward"] = pa.array(ward_lab, pa.string())
        cols["ward_version"] = pa.array(["2012", "2022"]).take(pa.array(new.astype(np.int8)))
        hints = {
            "psa": src["psa"],
            "district": src["district"],
            "neighborhood_cluster": src["neighborhood_cluster"],
            "block_group": bg_hint,
        }
        for name, hint_arr in hints.items():
            layer = layers[name]
            hint = pd.Series(pd.array(hint_arr, dtype="str"))
            idx, st = layer.assign(x, y, hint=hint, points=points)
            cols[name] = layer.label_of(idx)
            stats[name] = st.as_dict()
    else:
        for name in (
            "ward",
            "ward_version",
            "psa",
            "district",
            "neighborhood_cluster",
            "block_group",
        ):
            cols[name] = none
    for k in dc_src.SOURCE_ADMIN:
        cols[f"src_{k}"] = src[k]
    return cols, stats


def _quarantine_table(
    raws: list[RawFile], df: pd.DataFrame, reason: np.ndarray, detail: np.ndarray
) -> pa.Table:
    """The rejected rows as in their file (strings) plus source_file, source_row, reason, detail."""
    parts = []
    files = df["_file"].to_numpy()
    pos = df["_pos"].to_numpy()
    rejected = reason != None  # noqa: E711
    for i, raw in enumerate(raws):
        sel = np.flatnonzero(rejected & (files == i))
        if len(sel):
            t = raw.table.take(pa.array(pos[sel]))
            extra = {
                "source_file": pa.array([str(raw.path)] * len(sel), pa.string(), from_pandas=True),
                "source_row": pc.take(raw.source_row, pa.array(pos[sel])),
                "reason": pa.array(reason[sel], pa.string(), from_pandas=True),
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
