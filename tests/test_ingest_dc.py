"""DC MPD ingest on slices of the real shared files (and the full 2024 file once)."""

from __future__ import annotations

import csv
import gzip
import io
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from testkit import write_rows

from forecasting.incidents.ingest import REASONS, ingest, write_outputs
from forecasting.incidents.schema import CORE_COLUMNS

pytestmark = pytest.mark.realdata

DC_FILES = {
    "2024": "dc/crime/dc_crime_incidents_2024.csv.gz",
    "2022": "dc/crime/dc_crime_incidents_2022_jan-sep.tsv.gz",
    "2021": "dc/crime/dc_crime_incidents_2021_jan-apr.csv.gz",
    "adw": "dc/crime/dc_crime_adw_2019-2024.csv.gz",
    "burglary": "dc/crime/dc_crime_burglary_2019-2024.csv.gz",
    "homicide": "dc/crime/dc_crime_homicide_2019-2024.csv.gz",
}


def read_rows(path: Path) -> tuple[list[str], list[list[str]], str]:
    """Header, data rows and delimiter of a real file, via the csv module (independent of pyarrow)."""
    with gzip.open(path, "rt", encoding="utf-8-sig") as fh:
        text = fh.read()
    delim = "\t" if text.split("\n", 1)[0].count("\t") > 1 else ","
    rows = list(csv.reader(io.StringIO(text), delimiter=delim))
    return rows[0], rows[1:], delim


@pytest.mark.parametrize("name", sorted(DC_FILES))
def test_rows_in_equal_kept_plus_quarantined(data: Path, tmp_path: Path, name: str) -> None:
    header, rows, delim = read_rows(data / DC_FILES[name])
    step = max(1, len(rows) // 1500)
    part = write_rows(tmp_path / f"slice_{name}.csv.gz", header, rows[::step], delim)
    res = ingest("dc", [part], data_dir=data)
    n_in = len(rows[::step])
    s = res.summary
    assert s["rows_read"] == n_in
    assert s["rows_kept"] + s["rows_quarantined"] == n_in
    assert res.incidents.num_rows + res.quarantine.num_rows == n_in
    assert set(res.quarantine.column("reason").to_pylist()) <= set(REASONS)
    assert res.incidents.column_names[: len(CORE_COLUMNS)] == CORE_COLUMNS
    inc = res.incidents.to_pandas()
    assert inc["incident_id"].is_unique
    assert inc["severity"].notna().all()
    # Every kept and quarantined row traces back to a distinct source row.
    rows_seen = sorted(inc["source_row"].tolist() + res.quarantine.column("source_row").to_pylist())
    assert rows_seen == list(range(1, n_in + 1))


def test_full_2024_file_wards_agree_with_own_field(data: Path, tmp_path: Path) -> None:
    """Smoke test on the whole 2024 file; spatial-join wards agree with WARD for >= 99 %."""
    res = ingest("dc", [data / DC_FILES["2024"]], data_dir=data)
    paths = write_outputs(res, tmp_path / "incidents.parquet")
    assert res.summary["rows_read"] == 29286
    assert res.summary["rows_kept"] + res.summary["rows_quarantined"] == 29286
    inc = pq.read_table(paths["incidents"]).to_pandas()
    assert (inc["ward_version"] == "2022").all()
    both = inc["src_ward"].notna()
    agree = (inc.loc[both, "ward"] == inc.loc[both, "src_ward"]).mean()
    assert agree >= 0.99, agree
    # PSAs and clusters come from a join too, and mostly agree with the row's own.
    assert (inc["psa"] == inc["src_psa"]).mean() >= 0.95  # one PSA version only
    assert (inc["neighborhood_cluster"] == inc["src_neighborhood_cluster"]).mean() >= 0.97
    # 187 homicides in 2024 (MPD's total): multi-victim rows of one CCN are kept.
    assert (inc["offense"] == "HOMICIDE").sum() == 187
    assert inc["incident_id"].is_unique
    assert inc["incident_id"].str.contains("#2").any()
    # METHOD is the weapon.
    gun = inc["weapon"] == "GUN"
    assert inc.loc[gun, "weapon_involved"].all()
    theft = (inc["offense"] == "THEFT/OTHER") & (inc["weapon"] == "OTHERS")
    assert not inc.loc[theft, "weapon_involved"].any()
    # A 2005 start date on a 2024 report is not *the* time (lag over a year): reported is used.
    old = inc["occurred"] < pd.Timestamp("2020-01-01", tz="UTC")
    assert old.any() and (inc.loc[old, "time_source"] == "reported").all()
    assert paths["summary"].is_file() and paths["quarantine"].is_file()


def test_utc_to_local_across_dst_change(data: Path, tmp_path: Path) -> None:
    """Rows reported around the 10 Mar and 3 Nov 2024 changes: local hour and shift are right."""
    header, rows, _ = read_rows(data / DC_FILES["2024"])
    i = header.index("REPORT_DAT")
    pick = [r for r in rows if r[i][:10] in ("2024/03/10", "2024/11/03")]
    assert len(pick) > 40
    part = write_rows(tmp_path / "dst.csv", header, pick)
    inc = ingest("dc", [part], data_dir=data).incidents.to_pandas()
    ny = ZoneInfo("America/New_York")
    by_ccn = {r[header.index("CCN")]: r for r in pick}
    offsets = set()
    for _, row in inc.iterrows():
        raw = by_ccn[row["source_id"]][i]  # e.g. 2024/03/10 06:30:00+00 (UTC)
        utc = pd.Timestamp(raw.replace("+00", ""), tz="UTC")
        assert row["reported"] == utc
        local = utc.tz_convert(ny)
        offsets.add(local.utcoffset().total_seconds() / 3600)
        t_local = row["time"].tz_convert(row["timezone"])
        assert t_local.utcoffset() == t_local.astimezone(ny).utcoffset()
        h = t_local.hour
        expect = "DAY" if 7 <= h < 15 else "EVENING" if 15 <= h < 23 else "MIDNIGHT"
        assert row["shift"] == expect
    assert offsets == {-5.0, -4.0}  # both sides of the changes are present


def test_reduced_tsv_2022_and_2012_wards_before_2022(data: Path, tmp_path: Path) -> None:
    h22, r22, d22 = read_rows(data / DC_FILES["2022"])
    h21, r21, _ = read_rows(data / DC_FILES["2021"])
    a = write_rows(tmp_path / "a.tsv", h22, r22[:400], d22)
    b = write_rows(tmp_path / "b.csv", h21, r21[:400])
    res = ingest("dc", [a, b], data_dir=data)
    inc = res.incidents.to_pandas()
    from_a = inc["source_file"] == str(a)
    assert (inc.loc[from_a, "time_source"] == "reported").all()  # no START_DATE in that file
    assert (inc.loc[from_a, "ward_version"] == "2022").all()
    assert (inc.loc[~from_a, "ward_version"] == "2012").all()
    assert (inc.loc[~from_a, "ward"] == inc.loc[~from_a, "src_ward"]).mean() >= 0.97
    assert res.summary["files"][0]["delimiter"] == "\t"


def test_coordinate_fallbacks_state_plane_and_xy(data: Path, tmp_path: Path) -> None:
    """Without LATITUDE/LONGITUDE: XBLOCK/YBLOCK (state plane), then X/Y (lon/lat in 2021)."""
    for name in ("2024", "2021"):
        header, rows, _ = read_rows(data / DC_FILES[name])
        rows = [list(r) for r in rows[:300]]
        ilat, ilon = header.index("LATITUDE"), header.index("LONGITUDE")
        ixb, iyb = header.index("XBLOCK"), header.index("YBLOCK")
        truth = np.array([[float(r[ilat]), float(r[ilon])] for r in rows])
        for k, r in enumerate(rows):
            r[ilat] = r[ilon] = ""
            if k % 2:  # odd rows lose XBLOCK/YBLOCK too: X/Y are the last resort
                r[ixb] = r[iyb] = ""
        part = write_rows(tmp_path / f"nolatlon_{name}.csv", header, rows)
        res = ingest("dc", [part], data_dir=data)
        inc = res.incidents.to_pandas().sort_values("source_row")
        assert res.summary["rows_kept"] == 300
        got = inc[["lat", "lon"]].to_numpy()
        err_m = np.abs(got - truth).max(axis=1) * 111_000
        assert np.median(err_m) < 5 and err_m.max() < 60
        src = res.summary["coordinate_source"]
        assert src["xblock_state_plane"] == 150
        assert src["x_lonlat" if name == "2021" else "x_state_plane"] == 150


def test_overlapping_files_quarantine_duplicates(data: Path, tmp_path: Path) -> None:
    """The ADW extract repeats 2024 rows of the yearly file: those are duplicates, not victims."""
    h24, r24, _ = read_rows(data / DC_FILES["2024"])
    hadw, radw, _ = read_rows(data / DC_FILES["adw"])
    adw24 = [r for r in radw if r[hadw.index("YEAR")] == "2024"][:150]
    ccns = {r[hadw.index("CCN")] for r in adw24}
    y24 = [r for r in r24 if r[h24.index("CCN")] in ccns]
    a = write_rows(tmp_path / "y2024.csv", h24, y24)
    b = write_rows(tmp_path / "adw.csv", hadw, adw24)
    res = ingest("dc", [a, b], data_dir=data)
    q = res.quarantine.to_pandas()
    dups = q[q["reason"] == "duplicate"]
    overlap = {r[h24.index("CCN")] for r in y24}  # (one ADW CCN is not in the yearly file)
    repeats = sum(r[hadw.index("CCN")] in overlap for r in adw24)
    assert repeats >= 140 and len(dups) == repeats  # every repeat is caught, nothing else
    assert (dups["source_file"] == str(b)).all()
    assert res.summary["rows_read"] == len(y24) + len(adw24)


def test_synthetic_city_uses_dc_reader_without_boundaries(data: Path, tmp_path: Path) -> None:
    """A DC-schema log around 40 N, 76 W: no DC boundary join; --boundary gives the area check."""
    header, rows, _ = read_rows(data / DC_FILES["2024"])
    rows = [list(r) for r in rows[:200]]
    ilat, ilon = header.index("LATITUDE"), header.index("LONGITUDE")
    for r in rows:
        r[ilat] = f"{float(r[ilat]) - 38.9 + 40.0:.6f}"
        r[ilon] = f"{float(r[ilon]) + 77.0 - 76.0:.6f}"
    part = write_rows(tmp_path / "synthetic.csv", header, rows)
    res = ingest("synthetic", [part])
    inc = res.incidents.to_pandas()
    assert res.summary["rows_kept"] == 200
    assert (
        inc["city"].eq("synthetic").all() and inc["incident_id"].str.startswith("synthetic:").all()
    )
    assert inc["ward"].isna().all() and inc["psa"].isna().all()
    assert inc["timezone"].eq("America/New_York").all()
    # A boundary that covers only the northern half: the rest is out of area.
    import json

    lat_mid = float(np.median(inc["lat"]))
    box = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"name": "north"},
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [
                        [[-77, lat_mid], [-75, lat_mid], [-75, 41], [-77, 41], [-77, lat_mid]]
                    ],
                },
            }
        ],
    }
    bpath = tmp_path / "north.geojson"
    bpath.write_text(json.dumps(box))
    res2 = ingest("synthetic", [part], boundary=bpath)
    n_out = res2.summary["quarantined_by_reason"].get("out_of_area", 0)
    assert 60 <= n_out <= 140
    assert res2.summary["rows_kept"] + n_out == 200


def test_2021_export_local_times_labelled_utc_are_detected(data: Path, tmp_path: Path) -> None:
    """The early-2021 export writes local time with '+00': SHIFT gives it away; re-read as local.

    The same incidents in the later ADW extract (true UTC) then have the same instants
    and are recognised as duplicates.
    """
    h21, r21, _ = read_rows(data / DC_FILES["2021"])
    hadw, radw, _ = read_rows(data / DC_FILES["adw"])
    adw21 = [r for r in r21 if r[h21.index("OFFENSE")] == "ASSAULT W/DANGEROUS WEAPON"][:120]
    ccns = {r[h21.index("CCN")] for r in adw21}
    ext = [r for r in radw if r[hadw.index("CCN")] in ccns]
    a = write_rows(tmp_path / "y2021.csv", h21, adw21)
    b = write_rows(tmp_path / "adw.csv", hadw, ext)
    res = ingest("dc", [a, b], data_dir=data)
    basis = res.summary["time_basis"]
    assert basis[str(a)]["basis"].startswith("local")
    assert basis[str(b)]["basis"] == "utc"
    inc = res.incidents.to_pandas()
    first = inc[inc["source_file"] == str(a)].iloc[0]
    raw = next(r for r in adw21 if r[h21.index("CCN")] == first["source_id"])
    wall = pd.Timestamp(raw[h21.index("REPORT_DAT")].replace("+00", "")).tz_localize(
        "America/New_York"
    )
    assert first["reported"] == wall
    dups = res.summary["quarantined_by_reason"].get("duplicate", 0)
    assert dups >= 0.9 * len(ext)


def test_boundary_index_cache_gives_the_same_joins(
    data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import forecasting.incidents.ingest as ing

    header, rows, _ = read_rows(data / DC_FILES["2024"])
    part = write_rows(tmp_path / "slice.csv", header, rows[::40])
    monkeypatch.setenv("PATROL_CACHE_DIR", str(tmp_path / "cache"))
    ing._layer.cache_clear()
    ing._area.cache_clear()
    cold = ingest("dc", [part], data_dir=data)
    # One per join layer, and the city outline of the out-of-area check.
    assert len(list((tmp_path / "cache").glob("*.parquet"))) == 7
    ing._layer.cache_clear()
    ing._area.cache_clear()
    warm = ingest("dc", [part], data_dir=data)
    assert warm.incidents.equals(cold.incidents)
    assert warm.summary["admin_join"] == cold.summary["admin_join"]
    ing._layer.cache_clear()
    ing._area.cache_clear()


def test_admin_columns_constant_matches_output(data: Path, tmp_path: Path) -> None:
    from forecasting.incidents.ingest import ADMIN_COLUMNS

    header, rows, _ = read_rows(data / DC_FILES["2024"])
    part = write_rows(tmp_path / "s.csv", header, rows[:50])
    res = ingest("dc", [part], data_dir=data)
    assert res.incidents.column_names == CORE_COLUMNS + ADMIN_COLUMNS["dc"]
    syn = ingest("synthetic", [part])
    assert syn.incidents.column_names == CORE_COLUMNS + ADMIN_COLUMNS["synthetic"]
