"""Seattle SPD ingest on slices of the real shared files."""

from __future__ import annotations

import csv
import gzip
import io
import itertools
from datetime import datetime
from pathlib import Path

import pandas as pd
import pytest
from testkit import write_rows

from forecasting.incidents.ingest import REASONS, SchemaMismatchError, ingest
from forecasting.incidents.schema import CORE_COLUMNS

pytestmark = pytest.mark.realdata

SEA = "seattle/crime/seattle_spd_crime_data_{}.csv.gz"


def read_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        rows = list(csv.reader(io.StringIO(fh.read())))
    return rows[0], rows[1:]


@pytest.fixture(scope="module")
def y2018(data: Path) -> tuple[list[str], list[list[str]]]:
    return read_rows(data / SEA.format(2018))


def us_format(iso: str) -> str:
    """2018-11-04T01:47:00.000 -> 11/04/2018 01:47:00 AM (the portal CSV's format)."""
    if not iso:
        return iso
    return datetime.fromisoformat(iso).strftime("%m/%d/%Y %I:%M:%S %p")


def head_rows(path: Path, n: int) -> tuple[list[str], list[list[str]]]:
    """Header and the first ``n`` data rows (csv module, independent of the ingest's reader)."""
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        return header, list(itertools.islice(reader, n))


@pytest.mark.parametrize("year", range(2012, 2023))
def test_rows_in_equal_kept_plus_quarantined(data: Path, tmp_path: Path, year: int) -> None:
    """Every yearly file: a 3 000-row slice, each row kept or quarantined with a reason."""
    header, rows = head_rows(data / SEA.format(year), 3000)
    part = write_rows(tmp_path / f"s{year}.csv.gz", header, rows)
    n_in = len(rows)
    res = ingest("seattle", [part], data_dir=data)
    s = res.summary
    assert s["rows_read"] == n_in == s["rows_kept"] + s["rows_quarantined"]
    assert set(s["quarantined_by_reason"]) <= set(REASONS)
    q = res.quarantine.to_pandas()
    # Zero coordinates (SPD redaction) are quarantined, with the raw row kept.
    zero = q["Longitude"].astype(float).eq(0) if len(q) else pd.Series([], dtype=bool)
    assert (q.loc[zero, "reason"] == "zero_coordinates").all()
    inc = res.incidents.to_pandas()
    assert inc.columns[: len(CORE_COLUMNS)].tolist() == CORE_COLUMNS
    assert inc["incident_id"].str.startswith("seattle:").all() and inc["incident_id"].is_unique
    assert (inc["time_source"] == "occurred").mean() > 0.95
    assert inc["timezone"].eq("America/Los_Angeles").all()
    assert sorted(inc["source_row"].tolist() + q["source_row"].tolist()) == list(range(1, n_in + 1))


def test_ambiguous_dst_hour_localised_and_counted(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    """4 Nov 2018 01:00-02:00 happens twice in Seattle: earlier (PDT) instant taken, counted."""
    header, rows = y2018
    i = header.index("Offense Start DateTime")
    pick = [r for r in rows if r[i].startswith("2018-11-04T01:")]
    ctrl = [r for r in rows if r[i].startswith(("2018-11-04T00:", "2018-11-04T03:"))]
    assert len(pick) >= 5
    part = write_rows(tmp_path / "dst.csv", header, pick + ctrl)
    res = ingest("seattle", [part], data_dir=data)
    inc = res.incidents.to_pandas().set_index("source_id")
    assert res.summary["dst"]["ambiguous_occurred"] == len(
        [r for r in pick if float(r[-1] or 0) != 0]
    )
    for r in pick + ctrl:
        oid = r[header.index("Offense ID")]
        if oid not in inc.index:
            continue
        local = pd.Timestamp(r[i])
        offset_h = 7 if local.hour < 3 else 8  # 00:xx and 01:xx PDT; 03:xx PST
        assert inc.loc[oid, "occurred"] == (local + pd.Timedelta(hours=offset_h)).tz_localize("UTC")
        back = inc.loc[oid, "occurred"].tz_convert("America/Los_Angeles")
        assert back.tz_localize(None) == local


def test_skipped_dst_hour_moved_forward_and_counted(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    header, rows = y2018
    i = header.index("Offense Start DateTime")
    r = list(next(r for r in rows if r[i].startswith("2018-03-11T")))
    r[i] = "2018-03-11T02:30:00.000"  # does not exist in Seattle
    part = write_rows(tmp_path / "gap.csv", header, [r])
    res = ingest("seattle", [part], data_dir=data)
    assert res.summary["dst"]["nonexistent_occurred"] == 1
    t = res.incidents.column("occurred")[0].as_py()
    assert t == pd.Timestamp("2018-03-11 03:30", tz="America/Los_Angeles")


def test_portal_us_date_format_reads_like_iso(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    header, rows = y2018
    sl = rows[63000:63600]  # spans the November DST change
    cols = [
        header.index(c)
        for c in ("Offense Start DateTime", "Offense End DateTime", "Report DateTime")
    ]
    us = [[us_format(v) if j in cols else v for j, v in enumerate(r)] for r in sl]
    assert us[0][cols[0]].endswith(("AM", "PM"))
    a = ingest("seattle", [write_rows(tmp_path / "iso.csv", header, sl)], data_dir=data)
    b = ingest("seattle", [write_rows(tmp_path / "us.csv", header, us)], data_dir=data)
    cols_cmp = ["incident_id", "time", "occurred", "reported", "offense_code", "beat", "severity"]
    pd.testing.assert_frame_equal(
        a.incidents.select(cols_cmp).to_pandas(), b.incidents.select(cols_cmp).to_pandas()
    )
    assert a.summary["dst"] == b.summary["dst"]


def test_socrata_api_headers_map_cleanly(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    from forecasting.incidents.download import SEATTLE_API_TO_PORTAL

    header, rows = y2018
    portal_to_api = {v: k for k, v in SEATTLE_API_TO_PORTAL.items()}
    api_header = [portal_to_api[h] for h in header]
    a = ingest("seattle", [write_rows(tmp_path / "p.csv", header, rows[:500])], data_dir=data)
    b = ingest("seattle", [write_rows(tmp_path / "a.csv", api_header, rows[:500])], data_dir=data)
    assert a.incidents.select(CORE_COLUMNS[5:]).equals(b.incidents.select(CORE_COLUMNS[5:]))


def test_missing_or_old_schema_fails_naming_columns(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    header, rows = y2018
    drop = [header.index("Offense Code"), header.index("Latitude")]
    h2 = [h for j, h in enumerate(header) if j not in drop]
    r2 = [[v for j, v in enumerate(r) if j not in drop] for r in rows[:20]]
    path = write_rows(tmp_path / "missing.csv", h2, r2)
    with pytest.raises(SchemaMismatchError) as exc:
        ingest("seattle", [path], data_dir=data)
    text = str(exc.value)
    assert "missing.csv" in text and "offense_code" in text and "Latitude" in text
    old = ["RMS CDW ID", "General Offense Number", "Offense Code", "Summarized Offense Description"]
    path = write_rows(tmp_path / "old.csv", old, [["1", "2", "2305", "THEFT"]])
    with pytest.raises(SchemaMismatchError, match="pre-2019"):
        ingest("seattle", [path], data_dir=data)


def test_beats_by_join_agree_with_own_field(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    header, rows = y2018
    part = write_rows(tmp_path / "b.csv.gz", header, rows[::20])
    inc = ingest("seattle", [part], data_dir=data).incidents.to_pandas()
    known = inc["src_beat"].notna() & ~inc["src_beat"].isin(["UNKNOWN", "99"])
    assert (inc.loc[known, "beat"] == inc.loc[known, "src_beat"]).mean() >= 0.97
    assert (inc.loc[known, "precinct"] == inc.loc[known, "src_precinct"]).mean() >= 0.97
    assert (inc["mcpp"] == inc["src_mcpp"]).mean() >= 0.9


@pytest.mark.slow
def test_all_seattle_files(data: Path, tmp_path: Path) -> None:
    files = sorted((data / "seattle/crime").glob("seattle_spd_crime_data_*.csv.gz"))
    res = ingest("seattle", files, data_dir=data)
    s = res.summary
    assert s["rows_read"] == 720821 == s["rows_kept"] + s["rows_quarantined"]
    assert s["quarantined_by_reason"].get("duplicate", 0) == 0
    assert res.incidents.column("severity").null_count == 0


def test_renamed_later_portal_columns_map_cleanly(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    """The later tazs-3rd5 export renamed columns (Offense Date, NIBRS_offense_code, …)."""
    header, rows = y2018
    renamed = {
        "Offense Start DateTime": "Offense Date",
        "Offense Code": "NIBRS_offense_code",
        "Offense": "NIBRS Offense Code Description",
        "Offense Parent Group": "Offense Category",
        "Crime Against Category": "NIBRS Crime Against Category",
        "Group A B": "NIBRS Group AB",
        "MCPP": "Neighborhood",
        "100 Block Address": "Block Address",
    }
    keep = [j for j, h in enumerate(header) if h != "Offense End DateTime"]
    new_header = [renamed.get(header[j], header[j]) for j in keep]
    new_rows = [[r[j] for j in keep] for r in rows[:400]]
    a = ingest("seattle", [write_rows(tmp_path / "old.csv", header, rows[:400])], data_dir=data)
    b = ingest("seattle", [write_rows(tmp_path / "new.csv", new_header, new_rows)], data_dir=data)
    assert a.incidents.select(CORE_COLUMNS[5:]).equals(b.incidents.select(CORE_COLUMNS[5:]))
    assert b.incidents.column("src_mcpp").equals(a.incidents.column("src_mcpp"))


def test_admin_columns_constant_matches_output(
    data: Path, tmp_path: Path, y2018: tuple[list[str], list[list[str]]]
) -> None:
    from forecasting.incidents.ingest import ADMIN_COLUMNS

    header, rows = y2018
    res = ingest("seattle", [write_rows(tmp_path / "s.csv", header, rows[:50])], data_dir=data)
    assert res.incidents.column_names == CORE_COLUMNS + ADMIN_COLUMNS["seattle"]


def test_localise_same_whether_hours_tabled_or_factorised() -> None:
    """A column spanning a few years is localised through a dense hour table, one with an
    outlying year by factorised hours: both give pandas' instants, DST changes included."""
    import numpy as np

    from forecasting.incidents.ingest._times import _DENSE_HOURS, localise

    rng = np.random.default_rng(0)
    start = np.datetime64("2018-01-01T00:00", "us")
    span = np.timedelta64(3 * 365 * 24 * 3600, "s").astype("timedelta64[us]")
    naive = start + (rng.random(5000) * span.astype(np.int64)).astype("timedelta64[us]")
    naive[:2] = [np.datetime64("2018-11-04T01:30", "us"), np.datetime64("2019-03-10T02:30", "us")]
    outlier = np.concatenate([naive, [np.datetime64("1901-06-01T12:00", "us")]])
    assert (naive.max() - naive.min()) / np.timedelta64(1, "h") < _DENSE_HOURS
    assert (outlier.max() - outlier.min()) / np.timedelta64(1, "h") > _DENSE_HOURS
    dense, amb_d, gap_d = localise(naive, "America/Los_Angeles")
    fact, amb_f, gap_f = localise(outlier, "America/Los_Angeles")
    assert np.array_equal(dense, fact[:-1])
    assert np.array_equal(amb_d, amb_f[:-1]) and np.array_equal(gap_d, gap_f[:-1])
    assert amb_d[0] and gap_d[1]  # the repeated and the skipped hour are flagged
    # Elsewhere (pandas moves a skipped time to 03:00, the ingest by one hour: left out).
    rest = ~gap_d
    expected = (
        pd.DatetimeIndex(naive[rest])
        .tz_localize("America/Los_Angeles", ambiguous=True, nonexistent="shift_forward")
        .tz_convert("UTC")
        .tz_localize(None)
    )
    assert np.array_equal(dense[rest], expected.as_unit("us").to_numpy())
