"""The kept rows in the incident schema: the core columns, the joined admin units and the
row's own admin fields."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from forecasting.incidents.admin_join import (
    UniquePoints,
)
from forecasting.incidents.ingest import dc as dc_src
from forecasting.incidents.ingest import seattle as sea_src
from forecasting.incidents.ingest._arrow import (
    Columns,
    _const,
    _dictionary,
    _series,
    _strip_float,
    _ts,
    local_hours,
)
from forecasting.incidents.ingest._parse import _Offenses, _Parsed, _TimeChoice
from forecasting.incidents.ingest._read import RawFile
from patrol_io.shifts import SHIFTS, shift_codes

DC_WARDS_2022_FROM = pd.Timestamp("2022-01-01", tz=dc_src.TIMEZONE)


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
    shift_code = shift_codes(hours).astype(np.int8)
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
        "shift": pa.DictionaryArray.from_arrays(pa.array(shift_code), pa.array(list(SHIFTS))).cast(
            pa.string()
        ),
        "lat": pa.array(p.lat[keep], pa.float64()),
        "lon": pa.array(p.lon[keep], pa.float64()),
    }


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
