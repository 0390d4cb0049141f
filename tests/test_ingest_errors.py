"""Malformed files stop with an error naming the file; malformed rows are quarantined, never lost.

The property-based tests throw generated rows (in the real headers) at both
readers: each either raises an ``IngestError`` with a message or returns with
rows read = kept + quarantined and a reason on every quarantined row.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from testkit import write_rows

from forecasting.incidents.ingest import (
    REASONS,
    IngestError,
    MalformedFileError,
    SchemaMismatchError,
    StrictQuarantineError,
    ingest,
)

DC_HEADER = [
    "X",
    "Y",
    "CCN",
    "REPORT_DAT",
    "SHIFT",
    "METHOD",
    "OFFENSE",
    "BLOCK",
    "XBLOCK",
    "YBLOCK",
    "WARD",
    "ANC",
    "DISTRICT",
    "PSA",
    "NEIGHBORHOOD_CLUSTER",
    "BLOCK_GROUP",
    "CENSUS_TRACT",
    "VOTING_PRECINCT",
    "LATITUDE",
    "LONGITUDE",
    "BID",
    "START_DATE",
    "END_DATE",
    "OBJECTID",
    "OCTO_RECORD_ID",
]
DC_ROW = [
    "399581.51",
    "129706.92",
    "05094764",
    "2024/09/30 04:00:00+00",
    "MIDNIGHT",
    "GUN",
    "HOMICIDE",
    "100 - 146 BLOCK OF WAYNE PLACE SE",
    "399581.51",
    "129706.92",
    "8",
    "8D",
    "7",
    "707",
    "Cluster 39",
    "009803 3",
    "009803",
    "Precinct 124",
    "38.835153937",
    "-77.0048200518",
    "",
    "2024/09/29 08:40:00+00",
    "2024/09/30 13:30:00+00",
    "704765647",
    "",
]
SEA_HEADER = [
    "Report Number",
    "Offense ID",
    "Offense Start DateTime",
    "Offense End DateTime",
    "Report DateTime",
    "Group A B",
    "Crime Against Category",
    "Offense Parent Group",
    "Offense",
    "Offense Code",
    "Precinct",
    "Sector",
    "Beat",
    "MCPP",
    "100 Block Address",
    "Longitude",
    "Latitude",
]
SEA_ROW = [
    "2018-000059",
    "7640249989",
    "2018-01-01T00:00:00.000",
    "2018-01-01T00:30:00.000",
    "2018-01-01T00:36:00.000",
    "A",
    "PROPERTY",
    "DESTRUCTION/DAMAGE/VANDALISM OF PROPERTY",
    "Destruction/Damage/Vandalism of Property",
    "290",
    "N",
    "U",
    "U1",
    "UNIVERSITY",
    "50XX BLOCK OF 17TH AVE NE",
    "-122.309660884",
    "47.665644330",
]


def test_truncated_gzip_names_the_file(tmp_path: Path) -> None:
    good = write_rows(tmp_path / "full.csv.gz", DC_HEADER, [DC_ROW] * 3000)
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(MalformedFileError, match=r"cut\.csv\.gz.*(truncated|gzip)"):
        ingest("synthetic", [cut])


def test_not_utf8_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "latin1.csv"
    text = ",".join(DC_HEADER) + "\n" + ",".join(DC_ROW).replace("WAYNE", "WAYNÉ") + "\n"
    p.write_bytes(text.encode("latin-1"))
    with pytest.raises(MalformedFileError, match=r"latin1\.csv.*UTF-8"):
        ingest("synthetic", [p])


def test_empty_and_header_only_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(MalformedFileError, match="empty.csv"):
        ingest("synthetic", [empty])
    only = write_rows(tmp_path / "header.csv", DC_HEADER, [])
    res = ingest("synthetic", [only])
    assert res.summary["rows_read"] == 0 and res.incidents.num_rows == 0


def test_wrong_columns_name_what_is_missing(tmp_path: Path) -> None:
    p = write_rows(tmp_path / "other.csv", ["id", "when", "what"], [["1", "2024-01-01", "x"]])
    with pytest.raises(SchemaMismatchError) as exc:
        ingest("synthetic", [p])
    msg = str(exc.value)
    assert "other.csv" in msg and "CCN" in msg and "REPORT_DAT" in msg and "LATITUDE" in msg
    dup = write_rows(tmp_path / "dup.csv", ["CCN", "CCN"], [["1", "2"]])
    with pytest.raises(MalformedFileError, match="duplicate column"):
        ingest("synthetic", [dup])


def test_ragged_rows_quarantined_with_their_row_number(tmp_path: Path) -> None:
    rows = [DC_ROW, DC_ROW[:5], DC_ROW + ["extra"], DC_ROW]
    rows[3] = list(DC_ROW)
    rows[3][2] = "05094765"
    p = write_rows(tmp_path / "ragged.csv", DC_HEADER, rows)
    res = ingest("synthetic", [p])
    q = res.quarantine.to_pandas().sort_values("source_row")
    assert q["reason"].tolist() == ["malformed_row", "malformed_row"]
    assert q["source_row"].tolist() == [2, 3]
    assert res.incidents.column("source_row").to_pylist() == [1, 4]


def test_each_reason_is_reported(tmp_path: Path) -> None:
    def row(**kw: str) -> list[str]:
        r = dict(zip(DC_HEADER, DC_ROW, strict=True))
        r.update(kw)
        return [r[h] for h in DC_HEADER]

    rows = [
        row(CCN="1"),
        row(CCN="1"),  # duplicate
        row(CCN=""),  # missing id
        row(CCN="3", OFFENSE="JAYWALKING"),  # unknown offense
        row(CCN="4", REPORT_DAT="", START_DATE=""),  # missing time
        row(CCN="5", REPORT_DAT="yesterday", START_DATE=""),  # unparseable
        row(CCN="6", REPORT_DAT="1901/01/01 00:00:00+00", START_DATE=""),  # implausible
        row(CCN="7", LATITUDE="", LONGITUDE="", XBLOCK="", YBLOCK="", X="", Y=""),
        row(CCN="8", LATITUDE="north", LONGITUDE="-77", XBLOCK="", YBLOCK="", X="", Y=""),
        row(CCN="9", LATITUDE="0", LONGITUDE="0", XBLOCK="0", YBLOCK="0", X="0", Y="0"),
    ]
    res = ingest("synthetic", [write_rows(tmp_path / "reasons.csv", DC_HEADER, rows)])
    got = res.quarantine.to_pandas().set_index("CCN")["reason"].to_dict()
    assert res.summary["rows_kept"] == 1
    assert res.summary["quarantined_by_reason"] == {
        "duplicate": 1,
        "missing_id": 1,
        "unknown_offense": 1,
        "missing_time": 1,
        "unparseable_time": 1,
        "implausible_time": 1,
        "missing_coordinates": 1,
        "bad_coordinates": 1,
        "zero_coordinates": 1,
    }
    assert got["3"] == "unknown_offense" and got["5"] == "unparseable_time"
    detail = res.quarantine.to_pandas().set_index("CCN")["detail"]
    assert "JAYWALKING" in detail["3"] and "yesterday" in detail["5"]


def test_strict_makes_quarantine_an_error(tmp_path: Path) -> None:
    rows = [DC_ROW, DC_ROW[:3]]
    p = write_rows(tmp_path / "s.csv", DC_HEADER, rows)
    with pytest.raises(StrictQuarantineError, match="malformed_row: 1"):
        ingest("synthetic", [p], strict=True)
    out = tmp_path / "out" / "incidents.parquet"
    cmd = [sys.executable, "-m", "experiments.cli", "data", "ingest", "--city", "synthetic"]
    res = subprocess.run(
        [*cmd, "--input", str(p), "--out", str(out), "--strict"], capture_output=True, text=True
    )
    assert res.returncode == 3, res.stderr
    assert "quarantined malformed_row: 1" in res.stdout
    assert not out.exists() and (out.parent / "incidents.quarantine.parquet").exists()
    res = subprocess.run(
        [*cmd, "--input", str(p), "--out", str(out)], capture_output=True, text=True
    )
    assert res.returncode == 0 and out.exists()
    bad = subprocess.run(
        [*cmd, "--input", str(tmp_path / "nope.csv"), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "nope.csv" in bad.stderr


# Property-based: generated rows in the real headers. ---------------------------------

_text = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12
)
_value = st.one_of(
    _text,
    st.sampled_from(["", "0", "-0", "NaN", "1e309", "null", "  ", '"', "\n", "\r\n", ",", "\t"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**12), 10**12).map(str),
    st.sampled_from(
        [
            "2024/03/10 07:30:00+00",
            "2019-07-31 02:06:18+00:00",
            "2018-11-04T01:30:00.000",
            "11/04/2018 01:30:00 AM",
            "2018-03-11T02:30:00",
            "13/45/2020 99:99:99 PM",
            "1970/01/01 00:00:00+00",
            "9999-12-31T23:59:59",
        ]
    ),
)


def _rows(template: list[str]) -> st.SearchStrategy[list[list[str]]]:
    """Rows that start from a valid row and get some fields replaced, dropped or added."""

    def mutate(draw: st.DrawFn) -> list[str]:
        row = list(template)
        for j in draw(st.lists(st.integers(0, len(row) - 1), max_size=6)):
            row[j] = draw(_value)
        shape = draw(st.sampled_from(["same", "same", "same", "short", "long"]))
        if shape == "short":
            row = row[: draw(st.integers(0, len(row) - 1))]
        elif shape == "long":
            row = row + draw(st.lists(_value, min_size=1, max_size=3))
        return row

    return st.lists(st.composite(lambda draw: mutate(draw))(), min_size=1, max_size=12)


def _check(city: str, path: Path, n_rows: int, data: Path | None) -> None:
    try:
        res = ingest(city, [path], data_dir=data)
    except IngestError as exc:  # a clear error is fine: it must name the file
        assert path.name in str(exc)
        return
    s = res.summary
    assert s["rows_kept"] + s["rows_quarantined"] == s["rows_read"]
    assert res.incidents.num_rows + res.quarantine.num_rows == s["rows_read"]
    reasons = res.quarantine.column("reason").to_pylist()
    assert all(r in REASONS for r in reasons)
    assert res.incidents.column("severity").null_count == 0
    assert res.incidents.column("time").null_count == 0
    # rows read is what a CSV reader sees (csv module, header excluded)
    with open(path, newline="", encoding="utf-8") as fh:
        assert s["rows_read"] == sum(1 for _ in csv.reader(fh)) - 1 == n_rows


@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(rows=_rows(DC_ROW))
def test_dc_reader_never_crashes_or_loses_rows(
    tmp_path_factory: pytest.TempPathFactory, rows: list[list[str]]
) -> None:
    path = write_rows(tmp_path_factory.mktemp("dc") / "gen.csv", DC_HEADER, rows)
    _check("synthetic", path, len(rows), None)


@pytest.mark.realdata
@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(rows=_rows(SEA_ROW))
def test_seattle_reader_never_crashes_or_loses_rows(
    tmp_path_factory: pytest.TempPathFactory, data: Path, rows: list[list[str]]
) -> None:
    path = write_rows(tmp_path_factory.mktemp("sea") / "gen.csv", SEA_HEADER, rows)
    _check("seattle", path, len(rows), data)
