"""Which rows are rejected and why: one reason per row (the first in REASONS that applies),
and the quarantine table that keeps them as they were written."""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from forecasting.incidents.ingest._parse import _Offenses, _Parsed, _TimeChoice
from forecasting.incidents.ingest._read import RawFile
from forecasting.incidents.schema import QUARANTINE_COLUMNS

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
