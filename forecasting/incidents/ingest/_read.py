"""Reading one raw file into a table of strings, without losing a row.

Every column is read as text (values are parsed later, with the reasons for
failures kept); rows with the wrong number of fields are not dropped but come
back as ``bad_rows`` for the quarantine. Compression (gzip), the delimiter
(comma or tab) and a UTF-8 byte-order mark are detected from the first bytes.
A gzip file is inflated whole by ISA-L (``isal``, about 3x zlib, which is what
pyarrow's own gzip stream uses) and parsed from memory by pyarrow's
multi-threaded reader.
"""

from __future__ import annotations

import gzip
import io
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from forecasting.incidents.ingest._errors import MalformedFileError

_GZIP_MAGIC = b"\x1f\x8b"
_SNIFF_BYTES = 1 << 16


@dataclass
class RawFile:
    """A raw file's rows as strings; ``source_row`` is the 1-based data row of each."""

    path: Path
    columns: list[str]
    table: pa.Table  # all string columns, header names as in the file
    source_row: pa.Array  # int64, 1-based data row per table row
    bad_rows: list[tuple[int, str]] = field(default_factory=list)  # (data row, raw text)
    delimiter: str = ","

    @property
    def n_rows(self) -> int:
        return self.table.num_rows + len(self.bad_rows)


def _head_bytes(path: Path) -> tuple[bytes, bool]:
    with open(path, "rb") as fh:
        magic = fh.read(2)
    gz = magic == _GZIP_MAGIC
    try:
        if gz:
            with gzip.open(path, "rb") as fh:
                return fh.read(_SNIFF_BYTES), True
        with open(path, "rb") as fh:
            return fh.read(_SNIFF_BYTES), False
    except (OSError, EOFError, zlib.error) as exc:
        msg = f"{path}: not a readable gzip file ({exc}); download it again"
        raise MalformedFileError(msg) from exc


def _header(path: Path, head: bytes) -> tuple[list[str], str, bool]:
    bom = head.startswith(b"\xef\xbb\xbf")
    if bom:
        head = head[3:]
    first = head.split(b"\n", 1)[0].rstrip(b"\r")
    try:
        line = first.decode("utf-8")
    except UnicodeDecodeError as exc:
        msg = (
            f"{path}: the header is not UTF-8 text ({exc}); the portals publish UTF-8 CSV — "
            "re-export the file as UTF-8"
        )
        raise MalformedFileError(msg) from exc
    if not line.strip():
        msg = f"{path}: empty file or no header line; expected a CSV/TSV with a header row"
        raise MalformedFileError(msg)
    delim = "\t" if line.count("\t") > line.count(",") else ","
    names = next(iter(_csv_rows(line, delim)))
    names = [n.strip() for n in names]
    return names, delim, bom


def _csv_rows(text: str, delim: str) -> list[list[str]]:
    import csv

    return list(csv.reader(io.StringIO(text), delimiter=delim))


def _contents(path: Path) -> tuple[pa.Buffer, bool]:
    """The file's bytes, inflated when it is gzip; whether it was."""
    from isal import igzip

    data = path.read_bytes()
    if data[:2] != _GZIP_MAGIC:
        return pa.py_buffer(data), False
    try:
        return pa.py_buffer(igzip.decompress(data)), True
    except (OSError, EOFError, ValueError) as exc:
        msg = f"{path}: is truncated or corrupt (gzip: {exc}); download it again"
        raise MalformedFileError(msg) from exc


def read_raw(path: str | Path) -> RawFile:
    """Read ``path`` (CSV or TSV, optionally gzip) with every column as string."""
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: no such file; pass the raw crime file(s) with --input"
        raise FileNotFoundError(msg)
    contents, gz = _contents(path)
    names, delim, _bom = _header(path, contents[:_SNIFF_BYTES].to_pybytes())
    empty = [i + 1 for i, n in enumerate(names) if not n]
    dup = sorted({n for n in names if names.count(n) > 1})
    if empty or dup:
        msg = f"{path}: bad header: " + "; ".join(
            ([f"empty column name at position(s) {empty}"] if empty else [])
            + ([f"duplicate column name(s) {dup}"] if dup else [])
        )
        raise MalformedFileError(msg)
    bad: list[tuple[int | None, str]] = []

    def on_bad(row: pacsv.InvalidRow) -> str:
        bad.append((row.number, row.text))
        return "skip"

    def read(use_threads: bool, newlines: bool) -> pa.Table:
        return pacsv.read_csv(
            pa.BufferReader(contents),
            read_options=pacsv.ReadOptions(use_threads=use_threads),
            parse_options=pacsv.ParseOptions(
                delimiter=delim,
                newlines_in_values=newlines,
                ignore_empty_lines=False,
                invalid_row_handler=on_bad,
            ),
            convert_options=pacsv.ConvertOptions(
                column_types={n: pa.string() for n in names},
                strings_can_be_null=True,
                quoted_strings_can_be_null=True,
                null_values=[""],
            ),
        )

    try:
        # Fast path: no quoted newlines. A quoted newline splits a row into pieces whose
        # field counts cannot all be right (they sum to N + 1), so it shows up as bad
        # rows; then the file is read again, newline-aware and single-threaded (which
        # also gives the bad rows' numbers).
        table = read(True, False)
        if bad:
            bad.clear()
            table = read(False, True)
    except (pa.ArrowInvalid, OSError) as exc:
        text = str(exc)
        if "UTF8" in text or "utf8" in text.lower() and "invalid" in text.lower():
            what = "is not valid UTF-8 text; re-export it as UTF-8"
        else:
            what = "cannot be parsed as CSV" + (" (after inflating the gzip)" if gz else "")
        msg = f"{path}: {what} ({text.splitlines()[0] if text else type(exc).__name__})"
        raise MalformedFileError(msg) from exc
    # The first header name keeps a BOM in pyarrow's reading when one was present.
    table = table.rename_columns(names)
    bad_rows = [((n or 1) - 1, t) for n, t in bad]
    n_total = table.num_rows + len(bad_rows)
    rows = np.arange(1, n_total + 1, dtype=np.int64)
    if bad_rows:
        rows = np.delete(rows, [r - 1 for r, _ in bad_rows])
    return RawFile(path, names, table, pa.array(rows), bad_rows, delim)
