"""Risk tables from hour-of-week rates, the scenario pipeline, and the hourly tensors."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from experiments.cli import main as patrol
from forecasting.incidents.ingest import ingest, write_outputs
from forecasting.pipeline import risk_from_incidents, synthetic_incidents_for_scenario
from forecasting.space.build_tensors import build_hourly_tensor
from forecasting.space.net_geometry import read_net
from forecasting.space.risk_tables import fit_hour_of_week, zone_risk_table
from forecasting.space.tensors import HourlyTensor
from forecasting.space.zones import h3_zones_for_net
from patrol_io.risk_tables import RiskTableError, check_edge_zone, edge_risk_table, window_hours

TZ = "America/New_York"


def _planted(zone_lonlat: tuple[float, float], times: pd.DatetimeIndex, sev: float) -> pd.DataFrame:
    n = len(times)
    return pd.DataFrame(
        {
            "incident_id": [f"p:{i}" for i in range(n)],
            "time": times.tz_convert("UTC"),
            "lon": np.full(n, zone_lonlat[0]),
            "lat": np.full(n, zone_lonlat[1]),
            "severity": np.full(n, sev),
            "offense_group": ["robbery"] * n,
            "is_violent": [True] * n,
        }
    )


def test_hour_of_week_average_finds_a_planted_weekly_pattern() -> None:
    # four Mondays at 18:30 local, severity 5: rate 5 at Monday 18:00, 0 elsewhere
    times = pd.date_range("2024-01-01 18:30", periods=4, freq="7D", tz=TZ)
    inc = _planted((0.0, 0.0), times, 5.0)
    r = fit_hour_of_week(inc, np.array(["z1"] * 4, dtype=object), ["z0", "z1"],
                         fit_start=pd.Timestamp("2024-01-01", tz=TZ),
                         fit_end=pd.Timestamp("2024-01-29", tz=TZ), timezone=TZ)  # fmt: skip
    assert r.rates[1, 18] == pytest.approx(5.0)
    assert r.rates.sum() == pytest.approx(5.0) and r.rates[0].sum() == 0
    hours = window_hours("2024-02-05", "2024-02-05", TZ)
    zr = zone_risk_table(r, hours)
    z1 = zr[zr["zone_id"] == "z1"].set_index("hour_start")["risk"]
    assert z1[pd.Timestamp("2024-02-05 18:00", tz=TZ)] == pytest.approx(5.0)
    assert z1.sum() == pytest.approx(5.0)


def test_fit_counts_dst_hours_and_window_covers_the_last_midnight_shift() -> None:
    spring = window_hours("2024-03-10", "2024-03-10", TZ)  # 23-hour day, + 8 h of the next
    assert len(spring) == 23 + 8
    assert spring[-1] == pd.Timestamp("2024-03-11 07:00", tz=TZ)
    assert len(window_hours("2024-11-03", "2024-11-03", TZ)) == 25 + 8
    # one incident at 01:30 EDT and one at 01:30 EST on 3 Nov: Sunday 01:00 occurred twice
    t = pd.DatetimeIndex([pd.Timestamp("2024-11-03 05:30", tz="UTC"),
                          pd.Timestamp("2024-11-03 06:30", tz="UTC")])  # fmt: skip
    inc = _planted((0.0, 0.0), t.tz_convert(TZ), 1.0)
    r = fit_hour_of_week(inc, np.array(["a", "a"], dtype=object), ["a"],
                         fit_start="2024-11-03", fit_end="2024-11-04", timezone=TZ)  # fmt: skip
    assert r.rates[0, 6 * 24 + 1] == pytest.approx(1.0)  # 2 incidents / 2 occurrences


def test_edge_risk_refuses_zones_it_does_not_know() -> None:
    zr = pd.DataFrame({"zone_id": ["a"], "hour_start": [pd.Timestamp("2024-01-01", tz=TZ)],
                       "risk": [1.0]})  # fmt: skip
    ez = pd.DataFrame({"edge_id": ["e"], "zone_id": ["b"], "share": [1.0]})
    with pytest.raises(RiskTableError, match="zone"):
        edge_risk_table(zr, ez)
    with pytest.raises(RiskTableError, match="sum to"):
        check_edge_zone(pd.DataFrame({"edge_id": ["e", "f"], "zone_id": ["a", "a"],
                                      "share": [0.5, 0.2]}))  # fmt: skip


@pytest.fixture(scope="module")
def synth_incidents(synthetic_build: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Synthetic July-October log of the built city, through the real ingest."""
    out = tmp_path_factory.mktemp("inc")
    paths = synthetic_incidents_for_scenario(
        synthetic_build, start="2024-07-01", end="2024-10-31", seed=1,
        out_csv=out / "synth.csv.gz", incidents_parquet=out / "incidents.parquet",
    )  # fmt: skip
    return paths["incidents"]


def _tree_digest(root: Path, *, skip: str) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.relative_to(root).parts[0] != skip
    }


def test_pipeline_tables_keep_the_contract(synthetic_copy: Path, synth_incidents: Path) -> None:
    before = _tree_digest(synthetic_copy, skip="risk")
    res = risk_from_incidents(synthetic_copy, synth_incidents, fit_start="2024-07-01",
                              fit_end="2024-09-30")  # fmt: skip
    assert _tree_digest(synthetic_copy, skip="risk") == before  # nothing outside risk/ changed
    risk = synthetic_copy / "risk"
    for name in ("zone_risk", "edge_zone", "edge_risk"):
        assert res.paths[name] == risk / f"{name}.parquet"
    zs = pq.read_schema(risk / "zone_risk.parquet")
    assert zs.field("zone_id").type == pa.string()
    assert zs.field("hour_start").type == pa.timestamp("ns", tz=TZ)
    assert zs.field("risk").type == pa.float64()
    zr = pd.read_parquet(risk / "zone_risk.parquet")
    ez = pd.read_parquet(risk / "edge_zone.parquet")
    er = pd.read_parquet(risk / "edge_risk.parquet")
    check_edge_zone(ez)
    # every drivable edge has risk, and no edge the net does not have
    net = read_net(next(synthetic_copy.glob("*.net.xml")))
    assert set(er["edge_id"]) == set(net.edges["edge_id"])
    # the window is the scenario's date_window (+ the last MIDNIGHT shift)
    hrs = pd.DatetimeIndex(sorted(set(zr["hour_start"])))
    assert hrs[0] == pd.Timestamp("2024-10-01 00:00", tz=TZ)
    assert hrs[-1] == pd.Timestamp("2024-10-29 07:00", tz=TZ)
    # edge risk sums to zone risk, hour by hour
    per_hour_z = zr.groupby("hour_start")["risk"].sum()
    per_hour_e = er.groupby("hour_start")["risk"].sum()
    assert np.allclose(per_hour_z.to_numpy(), per_hour_e.reindex(per_hour_z.index).to_numpy())
    # and edge by edge: ρ_e(t) = Σ_z ρ_z(t)·share(z, e), recomputed here from the two tables
    assert zr["risk"].sum() > 0
    want = (
        ez.merge(zr, on="zone_id")
        .assign(risk=lambda d: d["risk"] * d["share"])
        .groupby(["edge_id", "hour_start"])["risk"]
        .sum()
    )
    got = er.set_index(["edge_id", "hour_start"])["risk"]
    got, want = got.align(want, fill_value=0.0)
    np.testing.assert_allclose(got.to_numpy(), want.to_numpy(), rtol=1e-9, atol=1e-12)
    # so each zone's risk is shared out over its edges exactly: Σ_e share·ρ_z = ρ_z
    per_zone = ez.merge(zr, on="zone_id").assign(part=lambda d: d["risk"] * d["share"])
    shared = per_zone.groupby(["zone_id", "hour_start"])["part"].sum()
    zone = zr.set_index(["zone_id", "hour_start"])["risk"].reindex(shared.index)
    np.testing.assert_allclose(shared.to_numpy(), zone.to_numpy(), rtol=1e-9, atol=1e-12)
    s = res.summary
    assert (
        s["snap"]["rows"] == s["snap"]["snapped"] + s["snap"]["too_far"] + s["snap"]["outside_area"]
    )


def test_no_risk_table_uses_incidents_after_the_fit_range(
    synthetic_copy: Path, synth_incidents: Path, tmp_path: Path
) -> None:
    """Scramble every incident after fit_end: zone_risk and edge_zone must not move."""
    inc = pd.read_parquet(synth_incidents)
    late = pd.to_datetime(inc["time"], utc=True) >= pd.Timestamp("2024-10-01", tz=TZ)
    assert late.sum() > 100
    moved = inc.copy()
    rng = np.random.default_rng(0)
    moved.loc[late, "lat"] = rng.permutation(moved.loc[late, "lat"].to_numpy()) + 0.0005
    moved.loc[late, "severity"] = 10.0
    moved_path = tmp_path / "moved.parquet"
    moved.to_parquet(moved_path)
    kw = {"fit_start": "2024-07-01", "fit_end": "2024-09-30"}
    a = risk_from_incidents(synthetic_copy, synth_incidents, out_dir=tmp_path / "a", **kw)
    b = risk_from_incidents(synthetic_copy, moved_path, out_dir=tmp_path / "b", **kw)
    for name in ("zone_risk", "edge_zone", "edge_risk"):
        pd.testing.assert_frame_equal(
            pd.read_parquet(a.paths[name]), pd.read_parquet(b.paths[name])
        )
    # power: fitting through October sees the change
    c = risk_from_incidents(synthetic_copy, moved_path, out_dir=tmp_path / "c",
                            fit_start="2024-07-01", fit_end="2024-10-31")  # fmt: skip
    assert not pd.read_parquet(c.paths["edge_zone"]).equals(pd.read_parquet(a.paths["edge_zone"]))


def test_hourly_tensor_counts_categories_calendar(synthetic_build: Path, synth_incidents: Path,
                                                  tmp_path: Path) -> None:  # fmt: skip
    inc = pd.read_parquet(synth_incidents)
    zones = h3_zones_for_net(read_net(next(synthetic_build.glob("*.net.xml"))), res=9)
    start, end = pd.Timestamp("2024-10-01", tz=TZ), pd.Timestamp("2024-11-01", tz=TZ)
    t = build_hourly_tensor(inc, zones, start=start, end=end, timezone=TZ)
    in_range = (pd.to_datetime(inc["time"], utc=True) >= start) & (
        pd.to_datetime(inc["time"], utc=True) < end
    )
    assert len(t.hours) == 31 * 24
    assert t.counts.sum() == in_range.sum()  # every incident lies in a zone of the net
    assert t.severity.sum() == pytest.approx(inc.loc[in_range, "severity"].sum(), rel=1e-5)
    groups = sum(v.sum() for k, v in t.by_category.items() if k.startswith("group:"))
    assert groups == t.counts.sum()
    assert t.by_category["violent"].sum() == inc.loc[in_range, "is_violent"].sum()
    assert t.calendar is not None and len(t.calendar) == len(t.hours)
    assert set(t.calendar["hour"]) == set(range(24))
    assert t.calendar["is_holiday"].sum() == 24  # Columbus Day, 14 Oct 2024
    back = HourlyTensor.load(t.save(tmp_path / "t.npz"))
    assert np.array_equal(back.counts, t.counts) and back.by_category.keys() == t.by_category.keys()
    pd.testing.assert_frame_equal(back.calendar, t.calendar)
    assert back.slice_hours(start, start + pd.Timedelta(days=1)).calendar.shape[0] == 24
    # DST: 3 Nov 2024 has 25 local hours
    t2 = build_hourly_tensor(inc, zones, start=pd.Timestamp("2024-11-03", tz=TZ),
                             end=pd.Timestamp("2024-11-04", tz=TZ), timezone=TZ)  # fmt: skip
    assert len(t2.hours) == 25


def test_cli_risk_and_tensors(synthetic_copy: Path, synth_incidents: Path, tmp_path: Path) -> None:
    rc = patrol(["data", "risk", "--scenario-dir", str(synthetic_copy), "--incidents",
                 str(synth_incidents), "--fit-start", "2024-07-01", "--fit-end", "2024-09-30"])  # fmt: skip
    assert rc == 0
    assert (synthetic_copy / "risk" / "run.json").is_file()
    _assert_zone_polygons_show(synthetic_copy)
    # Tables written elsewhere leave the scenario's polygons alone.
    before = (synthetic_copy / "zones.poly.xml").read_bytes()
    rc = patrol(["data", "risk", "--scenario-dir", str(synthetic_copy), "--incidents",
                 str(synth_incidents), "--fit-start", "2024-08-01", "--fit-end", "2024-09-30",
                 "--out-dir", str(tmp_path / "elsewhere")])  # fmt: skip
    assert rc == 0 and (synthetic_copy / "zones.poly.xml").read_bytes() == before
    out = tmp_path / "t.npz"
    rc = patrol(["data", "tensors", "--incidents", str(synth_incidents), "--scenario-dir",
                 str(synthetic_copy), "--start", "2024-07-01", "--end", "2024-10-31", "--out",
                 str(out)])  # fmt: skip
    assert rc == 0 and HourlyTensor.load(out).n_zones > 10
    # an incidents file without the schema's columns is refused with its name
    bad = tmp_path / "bad.parquet"
    pd.DataFrame({"x": [1]}).to_parquet(bad)
    assert patrol(["data", "risk", "--scenario-dir", str(synthetic_copy), "--incidents", str(bad),
                   "--fit-start", "2024-07-01", "--fit-end", "2024-09-30"]) == 2  # fmt: skip


def _assert_zone_polygons_show(sdir: Path) -> None:
    """zones.poly.xml draws each zone of edge_zone, filled by its mean zone_risk."""
    import xml.etree.ElementTree as ET

    polys = ET.parse(sdir / "zones.poly.xml").getroot().findall("poly")
    shown = {p.get("id", "")[len("zone_") :]: p for p in polys}
    zones = set(pd.read_parquet(sdir / "risk" / "edge_zone.parquet")["zone_id"].astype(str))
    assert set(shown) == zones
    mean = pd.read_parquet(sdir / "risk" / "zone_risk.parquet").groupby("zone_id")["risk"].mean()
    got = {z: float(p.findall("param")[0].get("value", "nan")) for z, p in shown.items()}
    assert np.allclose([got[z] for z in mean.index], mean.to_numpy(), rtol=1e-5)
    colours = {p.get("color") for p in polys}
    assert len(colours) > 5  # filled by risk, not one colour
    hottest = max(got, key=lambda z: got[z])
    assert shown[hottest].get("color", "").startswith("189,0,38")


def test_ingest_write_outputs_round_trip_is_what_the_pipeline_reads(
    synthetic_build: Path, tmp_path: Path
) -> None:
    paths = synthetic_incidents_for_scenario(synthetic_build, start="2024-10-01", end="2024-10-07",
                                             seed=2, out_csv=tmp_path / "s.csv")  # fmt: skip
    res = ingest("synthetic", [paths["csv"]])
    write_outputs(res, tmp_path / "incidents.parquet")
    inc = pd.read_parquet(tmp_path / "incidents.parquet")
    assert len(inc) == res.summary["rows_kept"] == res.summary["rows_read"]


def test_shrinkage_smooths_sparse_cells_and_keeps_each_zones_total() -> None:
    """With whole weeks, shrinking toward zone mean x city profile keeps zone totals."""
    rng = np.random.default_rng(0)
    t = pd.DatetimeIndex(pd.Timestamp("2024-01-01", tz=TZ) + pd.to_timedelta(
        rng.uniform(0, 28 * 24, 400), unit="h"))  # fmt: skip
    inc = _planted((0.0, 0.0), t, 1.0)
    inc["severity"] = rng.integers(1, 10, len(inc)).astype(float)
    zone_of = rng.choice(np.array(["a", "b", "c"], dtype=object), len(inc), p=[0.7, 0.29, 0.01])
    kw = {"fit_start": pd.Timestamp("2024-01-01", tz=TZ), "fit_end": pd.Timestamp("2024-01-29", tz=TZ),
          "timezone": TZ}  # fmt: skip
    plain = fit_hour_of_week(inc, zone_of, ["a", "b", "c"], **kw)
    shrunk = fit_hour_of_week(inc, zone_of, ["a", "b", "c"], shrink_weeks=4.0, **kw)
    assert np.allclose(plain.rates.sum(axis=1) * 4, shrunk.rates.sum(axis=1) * 4)
    assert (shrunk.rates[2] > 0).sum() > (plain.rates[2] > 0).sum()  # sparse zone smoothed
    assert plain.rates.sum(axis=1) * 4 == pytest.approx(
        [inc.loc[zone_of == z, "severity"].sum() for z in "abc"])  # fmt: skip
