"""The columns every row is checked on, parsed: times (and which one is the incident's),
coordinates, ids, duplicates, offenses."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from forecasting.incidents import severity as sev
from forecasting.incidents.admin_join import (
    unproject,
)
from forecasting.incidents.ingest import dc as dc_src
from forecasting.incidents.ingest._arrow import (
    Columns,
    _encode,
    _np_bool,
    _present,
    _series,
)
from forecasting.incidents.ingest._read import RawFile
from forecasting.incidents.ingest._times import NAT, ParsedTimes, parse_times
from patrol_io.shifts import SHIFTS, shift_codes

EARLIEST_PLAUSIBLE = np.datetime64("1990-01-01T00:00:00", "us")


DEFAULT_MAX_REPORT_LAG_DAYS = 365.0


OCCURRED_AFTER_REPORT_TOLERANCE_H = 1.0  # clocks of the two fields disagree a little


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
        nibrs = [None if v is None else sev.dc_nibrs_code(v) for v in labels]
    entries = [sev.offense(c) if c else None for c in nibrs]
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


COORD_SOURCES = [
    "none",
    "latlon",
    "xblock_state_plane",
    "xblock_lonlat",
    "x_state_plane",
    "x_lonlat",
]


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
    codes = {name: i for i, name in enumerate(SHIFTS)}
    src = pd.Series(pd.array(shift, dtype="str")).map(codes).to_numpy(dtype=float)
    out: dict[str, Any] = {}
    for i, raw in enumerate(raws):
        rows = np.flatnonzero((files == i) & ~np.isnan(src) & ~np.isnat(rep.utc))
        if len(rows) < 20:
            out[str(raw.path)] = {"basis": "utc", "evidence": "too few rows with SHIFT"}
            continue
        t = pd.DatetimeIndex(rep.utc[rows])
        as_utc = (
            shift_codes(np.asarray(t.tz_localize("UTC").tz_convert(tz).hour)) == src[rows]
        ).mean()
        as_local = (shift_codes(np.asarray(t.hour)) == src[rows]).mean()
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
