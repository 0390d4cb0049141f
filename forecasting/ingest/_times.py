"""Timestamps as the portals write them -> UTC instants, with DST handled and counted.

DC MPD files carry UTC offsets (``2024/09/30 04:00:00+00``, ``2019-07-31
02:06:18+00:00``); a DC value without an offset is UTC too. Seattle writes naive
local time, either ISO (``2018-01-01T00:36:00.000``, the Socrata API) or the
portal's US format (``01/01/2018 12:36:00 AM``). Naive local times are
localised explicitly: in the repeated hour of the autumn change the earlier
instant (daylight time) is taken, a time in the skipped spring hour is moved
forward one hour; both are counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

# Tried in order on the values still unparsed; %z formats give aware instants.
_AWARE_FORMATS = ["%Y-%m-%d %H:%M:%S%z", "%Y/%m/%d %H:%M:%S%z", "%m/%d/%Y %H:%M:%S%z"]
_NAIVE_FORMATS = [
    "%Y-%m-%d %H:%M:%S",
    "%m/%d/%Y %I:%M:%S %p",
    "%Y/%m/%d %H:%M:%S",
    "%m/%d/%Y %H:%M:%S",
    "%m/%d/%Y %I:%M %p",
    "%m/%d/%Y %H:%M",
    "%Y-%m-%d %H:%M",
    "%Y/%m/%d %H:%M",
    "%Y-%m-%d",
    "%m/%d/%Y",
    "%Y/%m/%d",
]

NAT = np.datetime64("NaT", "us")


@dataclass
class ParsedTimes:
    """UTC instants (``datetime64[us]``, NaT where absent or unparseable) and the counts."""

    utc: np.ndarray
    present: np.ndarray  # bool: a non-blank value was given
    unparseable: np.ndarray  # bool: present but no known format matched
    ambiguous: np.ndarray  # bool: naive local time in the repeated DST hour
    nonexistent: np.ndarray  # bool: naive local time in the skipped DST hour


def _normalise(arr: pa.Array) -> pa.Array:
    s = pc.utf8_trim_whitespace(arr)
    s = pc.replace_substring_regex(s, r"^(\d{4}-\d\d-\d\d)T", r"\1 ")
    s = pc.replace_substring_regex(s, r"(\d\d:\d\d:\d\d)[.,]\d+", r"\1")
    s = pc.replace_substring_regex(s, r"(?i)\s*(Z|UTC|GMT)$", "+00:00")
    s = pc.replace_substring_regex(s, r"\s+([+-]\d\d(:?\d\d)?)$", r"\1")
    return pc.replace_substring_regex(s, r"(?i)\s*([ap])\.?m\.?$", r" \1M")


def _to_us(values: pa.Array) -> np.ndarray:
    ints = pc.cast(pc.cast(values, pa.timestamp("us")), pa.int64())
    return ints.to_numpy(zero_copy_only=False).astype("datetime64[us]")


def parse_times(values: pa.ChunkedArray | pa.Array, *, local_tz: str | None) -> ParsedTimes:
    """Parse a string column; naive values are local time in ``local_tz`` (None: UTC)."""
    arr = values.combine_chunks() if isinstance(values, pa.ChunkedArray) else values
    arr = arr.cast(pa.string())
    n = len(arr)
    trimmed = pc.utf8_trim_whitespace(arr)
    present = pc.fill_null(pc.greater(pc.utf8_length(trimmed), 0), False).to_numpy(
        zero_copy_only=False
    )
    aware = np.full(n, NAT)
    naive = np.full(n, NAT)
    todo = np.flatnonzero(present)
    # Fast path: the whole column is ISO 8601 without offset (Socrata API).
    try:
        naive[todo] = _to_us(pc.take(trimmed, pa.array(todo)).cast(pa.timestamp("us")))
        todo = todo[:0]
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        pass
    if len(todo):
        norm = _normalise(pc.take(arr, pa.array(todo)))
        for fmt in _AWARE_FORMATS + _NAIVE_FORMATS:
            if not len(todo):
                break
            parsed = pc.strptime(norm, format=fmt, unit="us", error_is_null=True)
            ok = pc.is_valid(parsed).to_numpy(zero_copy_only=False)
            if ok.any():
                got = _to_us(pc.filter(parsed, pa.array(ok)))
                (aware if "%z" in fmt else naive)[todo[ok]] = got
                todo, norm = todo[~ok], pc.filter(norm, pa.array(~ok))
    ambiguous = np.zeros(n, dtype=bool)
    nonexistent = np.zeros(n, dtype=bool)
    has_naive = ~np.isnat(naive)
    if local_tz is not None:
        # Far-off years cannot be localised (and are implausible anyway): kept as if UTC.
        lo, hi = np.datetime64("1800-01-01", "us"), np.datetime64("2200-01-01", "us")
        far = has_naive & ((naive < lo) | (naive > hi))
        aware = np.where(far, naive, aware)
        naive = np.where(far, NAT, naive)
        has_naive &= ~far
    if local_tz is None or not has_naive.any():
        utc = np.where(has_naive, naive, aware)
    else:
        idx = pd.DatetimeIndex(naive[has_naive])
        # One pass for the common case; the repeated/skipped hours come back NaT and
        # only those few are localised again under the rules.
        first = _utc_us(idx.tz_localize(local_tz, ambiguous="NaT", nonexistent="NaT")).copy()
        odd = np.flatnonzero(np.isnat(first))
        amb = np.zeros(len(idx), dtype=bool)
        gap = np.zeros(len(idx), dtype=bool)
        if len(odd):
            sub = idx[odd]
            dst = sub.tz_localize(local_tz, ambiguous=np.ones(len(sub), bool), nonexistent="NaT")
            std = sub.tz_localize(
                local_tz, ambiguous=np.zeros(len(sub), bool), nonexistent=pd.Timedelta(hours=1)
            )
            g = np.asarray(dst.isna())
            first[odd] = np.where(g, _utc_us(std), _utc_us(dst))
            gap[odd] = g
            amb[odd] = ~g
        ambiguous[has_naive] = amb
        nonexistent[has_naive] = gap
        utc = aware.copy()
        utc[has_naive] = first
    unparseable = present & np.isnat(utc)
    return ParsedTimes(utc, present, unparseable, ambiguous, nonexistent)


def _utc_us(idx: pd.DatetimeIndex) -> np.ndarray:
    return idx.tz_convert("UTC").tz_localize(None).as_unit("us").to_numpy()
