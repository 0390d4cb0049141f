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


def _parse_formats(
    text: pa.Array, todo: np.ndarray, formats: list[str], aware: np.ndarray, naive: np.ndarray
) -> tuple[np.ndarray, pa.Array]:
    """Parse rows ``todo`` (their ``text``) by each format in turn: the rows left, their text."""
    for fmt in formats:
        if not len(todo):
            break
        parsed = pc.strptime(text, format=fmt, unit="us", error_is_null=True)
        ok = pc.is_valid(parsed).to_numpy(zero_copy_only=False)
        if ok.any():
            (aware if "%z" in fmt else naive)[todo[ok]] = _to_us(pc.filter(parsed, pa.array(ok)))
            todo, text = todo[~ok], pc.filter(text, pa.array(~ok))
    return todo, text


def _by_sample(text: pa.Array, size: int = 500) -> list[str]:
    """All formats, those matching most of an evenly spaced sample of ``text`` first."""
    formats = _AWARE_FORMATS + _NAIVE_FORMATS
    step = max(1, len(text) // size)
    sample = text.take(pa.array(np.arange(0, len(text), step)))
    hits = [
        pc.sum(pc.is_valid(pc.strptime(sample, format=f, unit="us", error_is_null=True))).as_py()
        for f in formats
    ]
    order = sorted(range(len(formats)), key=lambda i: -(hits[i] or 0))  # stable: ties keep order
    return [formats[i] for i in order]


def _to_us(values: pa.Array) -> np.ndarray:
    ints = pc.cast(pc.cast(values, pa.timestamp("us")), pa.int64())
    return ints.to_numpy(zero_copy_only=False).astype("datetime64[us]")


def parse_times(values: pa.ChunkedArray | pa.Array, *, local_tz: str | None) -> ParsedTimes:
    """Parse a string column; naive values are local time in ``local_tz`` (None: UTC)."""
    values = values.cast(pa.string())
    n = len(values)
    aware = np.full(n, NAT)
    naive = np.full(n, NAT)
    try:  # Fast path: every value is ISO 8601 without offset (Socrata API) or blank (null).
        naive = _to_us(values.cast(pa.timestamp("us")))
        present = ~np.isnat(naive)
        todo = np.zeros(0, dtype=np.int64)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        arr = values.combine_chunks() if isinstance(values, pa.ChunkedArray) else values
        trimmed = pc.utf8_trim_whitespace(arr)
        present = pc.fill_null(pc.greater(pc.utf8_length(trimmed), 0), False).to_numpy(
            zero_copy_only=False
        )
        todo = np.flatnonzero(present)
    if len(todo):
        # A file writes one format (or a few): the formats are tried in the order of
        # their matches in a sample, first on the values as written (most match), then
        # the rest normalised (``T``, fractions of seconds, ``Z``, ``a.m.``) through all.
        # The formats exclude one another, so the order changes only the speed.
        text = pc.take(trimmed, pa.array(todo))
        todo, text = _parse_formats(text, todo, _by_sample(text)[:1], aware, naive)
        if len(todo):
            text = _normalise(text)
            todo, text = _parse_formats(text, todo, _by_sample(text), aware, naive)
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
        first, amb, gap = localise(naive[has_naive], local_tz)
        ambiguous[has_naive] = amb
        nonexistent[has_naive] = gap
        utc = aware.copy()
        utc[has_naive] = first
    unparseable = present & np.isnat(utc)
    return ParsedTimes(utc, present, unparseable, ambiguous, nonexistent)


def localise(naive: np.ndarray, tz: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Naive local times -> (UTC instants, in repeated hour, in skipped hour).

    Time-zone offsets change on the hour, so each distinct local *hour* is
    localised once (pandas, with the DST rules) and its offset applied to every
    time in it: 721 k Seattle times fall into ~90 k distinct hours.
    """
    us = naive.astype("datetime64[us]").astype(np.int64)
    codes, uniq = hour_table(us)
    idx = pd.DatetimeIndex(uniq.astype("datetime64[us]"))
    ones, zeros = np.ones(len(idx), bool), np.zeros(len(idx), bool)
    shift = pd.Timedelta(hours=1)
    dst = _utc_us(idx.tz_localize(tz, ambiguous=ones, nonexistent=shift)).astype(np.int64)
    std = _utc_us(idx.tz_localize(tz, ambiguous=zeros, nonexistent=shift)).astype(np.int64)
    gap_h = np.asarray(idx.tz_localize(tz, ambiguous=ones, nonexistent="NaT").isna())
    amb_h = (dst != std) & ~gap_h
    # Repeated hour: the earlier instant (daylight time). Skipped hour: the offset in
    # force before the change, i.e. moved forward by the skipped hour (02:30 -> 03:30).
    offset = np.where(gap_h, std, dst) - uniq
    utc = (us + offset[codes]).astype("datetime64[us]")
    return utc, amb_h[codes], gap_h[codes]


HOUR_US = np.int64(3_600_000_000)
_DENSE_HOURS = 300_000  # ~34 years: below, a table over the range beats hashing


def hour_table(us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hours (as µs) that ``us`` falls in: (index per value, table of hour starts).

    Offsets change on the hour, so per-hour work (DST lookups) runs once per
    table entry. Times of a few decades span a small dense range of hours,
    indexed by subtraction; a wider spread is factorised.
    """
    hours = us // HOUR_US
    if len(hours) == 0:
        return hours, hours * HOUR_US
    lo, hi = hours.min(), hours.max()
    if hi - lo < _DENSE_HOURS:
        return hours - lo, np.arange(lo, hi + 1, dtype=np.int64) * HOUR_US
    codes, uniq = pd.factorize(hours)
    return codes, uniq * HOUR_US


def _utc_us(idx: pd.DatetimeIndex) -> np.ndarray:
    return idx.tz_convert("UTC").tz_localize(None).as_unit("us").to_numpy()
