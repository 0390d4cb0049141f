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
from forecasting.admin_join import PolygonLayer, project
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


def _col(raw: RawFile, mapping: dict[str, str], name: str) -> pa.ChunkedArray | None:
    return raw.table.column(mapping[name]) if name in mapping else None


def _stage(city: str, raw: RawFile, file_no: int) -> pd.DataFrame:
    """The file's columns under canonical names (strings), one row per parsed row."""
    schema = sea_src.SCHEMA if city == "seattle" else dc_src.SCHEMA
    mapping = schema.resolve(raw.path, raw.columns)
    n = raw.table.num_rows
    data: dict[str, Any] = {}
    for name in schema.aliases:
        col = _col(raw, mapping, name)
        data[name] = (
            pd.Series(pd.array(col.combine_chunks(), dtype="str")) if col is not None else None
        )
    df = pd.DataFrame({k: v for k, v in data.items() if v is not None})
    for k, v in data.items():
        if v is None:
            df[k] = pd.Series([None] * n, dtype="str")
    df["_file"] = np.int32(file_no)
    df["_pos"] = np.arange(n, dtype=np.int64)
    df["_has_object_id"] = "object_id" in mapping
    return df


def _strip_float(s: pd.Series) -> pd.Series:
    """'8.0' -> '8', ' 705 ' -> '705'; other text unchanged."""
    s = s.str.strip()
    return s.str.replace(r"^(\d+)\.0+$", r"\1", regex=True)


def _lookup(values: pd.Series, fn: Any) -> np.ndarray:
    """Apply ``fn`` once per distinct value (labels repeat a lot)."""
    codes, uniques = pd.factorize(values, use_na_sentinel=True)
    mapped = np.array([fn(u) for u in uniques] + [None], dtype=object)
    return mapped[codes]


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
    raws: list[RawFile] = []
    frames = []
    for i, path in enumerate(inputs):
        raw = read_raw(path)
        raws.append(raw)
        frames.append(_stage(city, raw, i))
    df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    n = len(df)
    reason = np.full(n, None, dtype=object)
    detail = np.full(n, None, dtype=object)

    def flag(mask: np.ndarray, why: str, what: np.ndarray | str | None = None) -> None:
        m = mask & (reason == None)  # noqa: E711 - elementwise on an object array
        reason[m] = why
        if what is not None:
            detail[m] = what[m] if isinstance(what, np.ndarray) else what

    # Times (UTC instants).
    occ = parse_times(pa.array(df["occurred"]), local_tz=None if city != "seattle" else tz)
    rep = parse_times(pa.array(df["reported"]), local_tz=None if city != "seattle" else tz)
    # Offenses -> NIBRS.
    if city == "seattle":
        code = _lookup(df["offense_code"], lambda v: sev.normalise_nibrs_code(v))
        nibrs = code
        offense_label = df["offense"].to_numpy(dtype=object)
    else:
        code = _lookup(df["offense"], sev.normalise_dc_label)
        nibrs = _lookup(df["offense"], sev.dc_nibrs_code)
        offense_label = df["offense"].to_numpy(dtype=object)
    entries = _lookup(pd.Series(nibrs, dtype="str"), lambda v: sev.NIBRS.get(v))
    # Coordinates.
    lat, lon, coord_src, coord_present, coord_bad = _coordinates(city, df)

    ids = df["id"].str.strip()
    flag(_duplicates(city, df, ids, occ.utc, rep.utc), "duplicate")
    flag(ids.isna().to_numpy(), "missing_id")
    unknown = np.array([e is None for e in entries])
    raw_off = (df["offense_code"] if city == "seattle" else df["offense"]).to_numpy(dtype=object)
    flag(unknown, "unknown_offense", np.array([f"offense {v!r}" for v in raw_off], dtype=object))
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
    occ_ok = occ_in & ~occ_after_rep & ~occ_too_early
    use_occ = occ_ok
    chosen = np.where(use_occ, occ.utc, np.where(rep_ok, rep.utc, NAT))
    flag(~occ.present & ~rep.present, "missing_time")
    unparse = (occ.unparseable | rep.unparseable) & np.isnat(chosen)
    raw_t = (
        np.array(
            [f"occurred {o!r}, reported {r!r}" for o, r in zip(df["occurred"], df["reported"])],
            dtype=object,
        )
        if unparse.any() or np.isnat(chosen).any()
        else None
    )
    flag(unparse, "unparseable_time", raw_t)
    flag(np.isnat(chosen), "implausible_time", raw_t)
    # Coordinates.
    flag(~coord_present, "missing_coordinates")
    flag(coord_bad, "bad_coordinates")
    flag((lat == 0) | (lon == 0), "zero_coordinates")
    x, y = project(np.nan_to_num(lon), np.nan_to_num(lat), crs)
    if area is not None:
        cand = np.flatnonzero(reason == None)  # noqa: E711
        inside = np.zeros(n, dtype=bool)
        idx, _ = area.assign(x[cand], y[cand])
        inside[cand] = idx >= 0
        flag(~inside, "out_of_area", "outside " + area.name)
    keep = np.flatnonzero(reason == None)  # noqa: E711

    # Assemble kept rows.
    k_utc = chosen[keep]
    local = pd.DatetimeIndex(k_utc).tz_localize("UTC").tz_convert(tz)
    hours = np.asarray(local.hour)
    shift = np.where(
        (hours >= 7) & (hours < 15),
        "DAY",
        np.where((hours >= 15) & (hours < 23), "EVENING", "MIDNIGHT"),
    ).astype(object)
    ent = entries[keep]
    source_id = ids.to_numpy(dtype=object)[keep]
    incident_id = _incident_ids(city, source_id)
    file_names = np.array([str(r.path) for r in raws], dtype=object)
    src_rows = np.concatenate([r.source_row.to_numpy() for r in raws])
    offsets = np.cumsum([0] + [r.table.num_rows for r in raws])
    gpos = offsets[df["_file"].to_numpy()] + df["_pos"].to_numpy()
    lag_h = np.where(both, lag / np.timedelta64(1, "h"), np.nan)[keep]
    weapon = (
        df["method"].str.strip().str.upper().to_numpy(dtype=object)[keep]
        if city != "seattle"
        else np.full(len(keep), None, dtype=object)
    )
    if city == "seattle":
        weapon_involved = np.array([True if e.implies_weapon else None for e in ent], dtype=object)
    else:
        weapon_involved = np.array(
            [(w in ("GUN", "KNIFE")) or e.implies_weapon for w, e in zip(weapon, ent)], dtype=object
        )
    core = {
        "incident_id": pa.array(incident_id, pa.string(), from_pandas=True),
        "city": pa.array(np.full(len(keep), city, dtype=object), pa.string(), from_pandas=True),
        "source_id": pa.array(source_id, pa.string(), from_pandas=True),
        "source_file": pa.array(
            file_names[df["_file"].to_numpy()[keep]], pa.string(), from_pandas=True
        ),
        "source_row": pa.array(src_rows[gpos[keep]], pa.int64()),
        "time": _ts(k_utc),
        "time_source": pa.array(
            np.where(use_occ[keep], "occurred", "reported"), pa.string(), from_pandas=True
        ),
        "occurred": _ts(occ.utc[keep]),
        "reported": _ts(rep.utc[keep]),
        "report_lag_h": pa.array(lag_h, pa.float64(), from_pandas=True),
        "timezone": pa.array(np.full(len(keep), tz, dtype=object), pa.string(), from_pandas=True),
        "offense": pa.array(offense_label[keep], pa.string(), from_pandas=True),
        "offense_code": pa.array(code[keep], pa.string(), from_pandas=True),
        "offense_group": pa.array([e.group for e in ent], pa.string(), from_pandas=True),
        "severity": pa.array([e.severity for e in ent], pa.float64()),
        "is_violent": pa.array([e.is_violent for e in ent], pa.bool_()),
        "is_property": pa.array([e.is_property for e in ent], pa.bool_()),
        "weapon_involved": pa.array(weapon_involved, pa.bool_()),
        "weapon": pa.array(weapon, pa.string(), from_pandas=True),
        "shift": pa.array(shift, pa.string(), from_pandas=True),
        "lat": pa.array(lat[keep], pa.float64()),
        "lon": pa.array(lon[keep], pa.float64()),
    }
    schema_fields = list(CORE_FIELDS)
    arrays = [core[f.name] for f in schema_fields]
    admin, admin_stats = _admin_columns(city, df.iloc[keep], x[keep], y[keep], local, layers)
    for name, values in admin.items():
        schema_fields.append(pa.field(name, pa.string()))
        arrays.append(pa.array(values, pa.string(), from_pandas=True))
    incidents = pa.Table.from_arrays(arrays, schema=pa.schema(schema_fields))

    quarantine = _quarantine_table(raws, df, reason, detail)
    rows_read = sum(r.n_rows for r in raws)
    by_reason = {r: 0 for r in REASONS}
    for r, c in zip(*np.unique(reason[reason != None].astype(str), return_counts=True)):  # noqa: E711
        by_reason[str(r)] = int(c)
    by_reason["malformed_row"] = sum(len(r.bad_rows) for r in raws)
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
            "reported": int(len(keep) - use_occ[keep].sum()),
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
        "coordinate_source": {
            str(k): int(v)
            for k, v in zip(*np.unique(coord_src[keep].astype(str), return_counts=True))
        },
        "admin_join": admin_stats,
        "max_report_lag_days": max_report_lag_days,
        "seconds": round(_time.perf_counter() - t0, 3),
    }
    if rows_read != summary["rows_kept"] + summary["rows_quarantined"]:  # pragma: no cover
        msg = f"internal error: {rows_read} rows read but {summary['rows_kept']} kept + {summary['rows_quarantined']} quarantined"
        raise IngestError(msg)
    return IngestResult(incidents, quarantine, summary)


def _ts(values: np.ndarray) -> pa.Array:
    return pa.array(values.astype("datetime64[us]"), pa.timestamp("us")).cast(TS)


def _coordinates(
    city: str, df: pd.DataFrame
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lat, lon (WGS84), where they came from, whether any were given, whether they are bad."""

    def num(name: str) -> tuple[np.ndarray, np.ndarray]:
        s = df[name]
        present = s.notna().to_numpy() & (s.str.strip() != "").fillna(False).to_numpy()
        return pd.to_numeric(s, errors="coerce").to_numpy(dtype=float), present

    lat, plat = num("lat")
    lon, plon = num("lon")
    present = plat & plon
    src = np.where(present, "latlon", None).astype(object)
    bad = present & (np.isnan(lat) | np.isnan(lon) | (np.abs(lat) > 90) | (np.abs(lon) > 180))
    if city != "seattle":
        # Fall back to XBLOCK/YBLOCK (state plane), then X/Y (lon/lat or state plane).
        need = ~present | bad | (lat == 0) | (lon == 0)
        if need.any():
            from forecasting.admin_join import unproject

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


def _incident_ids(city: str, source_id: np.ndarray) -> np.ndarray:
    """``<city>:<source id>``, with ``#2``, ``#3``… for further rows of the same id."""
    s = pd.Series(source_id, dtype="str")
    k = s.groupby(s).cumcount().to_numpy()
    base = (city + ":" + s).to_numpy(dtype=object)
    return np.where(k == 0, base, base + "#" + (k + 1).astype(str)).astype(object)


def _admin_columns(
    city: str,
    kept: pd.DataFrame,
    x: np.ndarray,
    y: np.ndarray,
    local: pd.DatetimeIndex,
    layers: dict[str, Any],
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    n = len(kept)
    cols: dict[str, np.ndarray] = {}
    stats: dict[str, Any] = {}
    none = np.full(n, None, dtype=object)
    if city == "seattle":
        src = {
            k: kept[k].str.strip().str.upper().to_numpy(dtype=object) for k in sea_src.SOURCE_ADMIN
        }
        for name in ("beat", "mcpp"):
            layer = layers.get(name)
            if layer is None:
                cols[name] = none
                continue
            idx, st = layer.assign(x, y, hint=src[name])
            cols[name] = layer.label_of(idx)
            stats[name] = st.as_dict()
            if name == "beat":
                beat_prec = layer.label_of(idx, "first_precinct")
            else:
                mcpp_prec = layer.label_of(idx, "PRECINCT")
        beat_prec = locals().get("beat_prec", none)
        mcpp_prec = locals().get("mcpp_prec", none)
        cols["precinct"] = np.where(pd.isna(beat_prec), mcpp_prec, beat_prec).astype(object)
        for k in sea_src.SOURCE_ADMIN:
            cols[f"src_{k}"] = (
                src[k]
                if k in ("beat", "mcpp", "precinct", "sector")
                else kept[k].to_numpy(dtype=object)
            )
        return cols, stats
    src = {}
    for k in dc_src.SOURCE_ADMIN:
        s = kept[k]
        src[k] = (_strip_float(s) if k in dc_src.INTEGER_LIKE else s.str.strip()).to_numpy(
            dtype=object
        )
    bg_hint = (
        pd.Series(src["block_group"], dtype="str")
        .str.replace(r"^(\d{6}) (\d)$", r"11001\1\2", regex=True)
        .to_numpy(dtype=object)
    )
    if city == "dc" and layers:
        new = np.asarray(local >= DC_WARDS_2022_FROM)
        ward = np.full(n, None, dtype=object)
        version = np.where(new, "2022", "2012").astype(object)
        for ver, mask in (("2022", new), ("2012", ~new)):
            if mask.any():
                layer = layers[f"ward_{ver}"]
                idx, st = layer.assign(x[mask], y[mask], hint=src["ward"][mask])
                ward[mask] = layer.label_of(idx)
                stats[f"ward_{ver}"] = st.as_dict()
        cols["ward"] = ward
        cols["ward_version"] = version
        for name, hint in (
            ("psa", src["psa"]),
            ("district", src["district"]),
            ("neighborhood_cluster", src["neighborhood_cluster"]),
            ("block_group", bg_hint),
        ):
            layer = layers[name]
            idx, st = layer.assign(x, y, hint=hint)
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
