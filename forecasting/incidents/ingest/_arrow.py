"""Column helpers of the ingest: arrow arrays to numpy masks, codes, constants, local hours."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from forecasting.incidents.ingest._times import HOUR_US, hour_table
from forecasting.incidents.schema import TS

Columns = dict[str, pa.ChunkedArray]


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


def _ts(values: np.ndarray) -> pa.Array:
    return pa.array(values.astype("datetime64[us]"), pa.timestamp("us")).cast(TS)


def local_hours(utc: np.ndarray, tz: str) -> np.ndarray:
    """Local hour of day of UTC instants; the offset is looked up once per distinct UTC hour."""
    us = utc.astype("datetime64[us]").astype(np.int64)
    codes, uniq = hour_table(us)
    local = pd.DatetimeIndex(uniq.astype("datetime64[us]")).tz_localize("UTC")
    offset = local.tz_convert(tz).tz_localize(None).as_unit("us").asi8 - local.as_unit("us").asi8
    return ((us + offset[codes]) // HOUR_US) % 24
