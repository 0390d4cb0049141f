"""The synthetic incident log: DC's MPD schema, seeded, Hawkes-like, and readable by the ingest."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments.cli import main as patrol
from forecasting.incidents.ingest import ingest
from forecasting.incidents.synthetic import (
    DC2024_OFFENSE_COUNTS,
    MPD_COLUMNS,
    SynthParams,
    SynthParamsError,
    block_points_from_net,
    simulate,
    write_synthetic_log,
)

BBOX = (-76.011, 39.9915, -75.989, 40.0085)  # the synthetic city's ~1.9 km box


def _params(**kw: object) -> SynthParams:
    base: dict[str, object] = {"bbox": BBOX, "start": "2024-01-01", "end": "2024-03-31", "seed": 0}
    base.update(kw)
    return SynthParams(**base)  # type: ignore[arg-type]


@pytest.mark.realdata
def test_columns_are_those_of_the_dc_2024_file(data: Path) -> None:
    with gzip.open(data / "dc/crime/dc_crime_incidents_2024.csv.gz", "rt") as fh:
        header = fh.readline().strip().split(",")
    assert header == MPD_COLUMNS
    assert len(MPD_COLUMNS) == 25


def test_same_seed_same_file_other_seed_other_file(tmp_path: Path) -> None:
    a, _ = write_synthetic_log(tmp_path / "a.csv", _params(seed=3))
    b, _ = write_synthetic_log(tmp_path / "b.csv", _params(seed=3))
    c, _ = write_synthetic_log(tmp_path / "c.csv", _params(seed=4))
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_round_trip_through_the_dc_ingest(tmp_path: Path) -> None:
    """The same reader as DC: rows in = kept + quarantined, and here none is quarantined."""
    out, rows = write_synthetic_log(tmp_path / "synth.csv.gz", _params())
    res = ingest("synthetic", [out], strict=True)
    s = res.summary
    assert s["rows_read"] == len(rows)
    assert s["rows_read"] == s["rows_kept"] + s["rows_quarantined"]
    assert s["rows_quarantined"] == 0
    inc = res.incidents.to_pandas() if hasattr(res.incidents, "to_pandas") else res.incidents
    assert set(inc["offense"]) <= set(DC2024_OFFENSE_COUNTS)
    # times are UTC in the file and come back as the occurrence time (START_DATE)
    assert (inc["time_source"] == "occurred").all()
    start = pd.to_datetime(rows["START_DATE"], format="%Y/%m/%d %H:%M:%S+00", utc=True)
    assert (pd.to_datetime(inc["time"], utc=True).to_numpy() == start.to_numpy()).all()
    assert np.allclose(inc["lat"], rows["LATITUDE"].astype(float))
    assert (inc["timezone"] == "America/New_York").all()


def test_events_lie_in_the_box_at_block_points_and_shifts_follow_report_time(
    tmp_path: Path,
) -> None:
    _, rows = write_synthetic_log(tmp_path / "s.csv", _params())
    lat, lon = rows["LATITUDE"].astype(float), rows["LONGITUDE"].astype(float)
    assert lon.between(BBOX[0] - 1e-6, BBOX[2] + 1e-6).all()
    assert lat.between(BBOX[1] - 1e-6, BBOX[3] + 1e-6).all()
    # block centroids: far fewer distinct locations than incidents, crime repeats there
    per_point = rows.groupby(["LATITUDE", "LONGITUDE"]).size()
    assert len(per_point) <= 19 * 19  # the 100 m lattice over a 1.9 km box
    assert per_point.max() >= 15
    rep = pd.to_datetime(rows["REPORT_DAT"], format="%Y/%m/%d %H:%M:%S+00", utc=True)
    h = rep.dt.tz_convert("America/New_York").dt.hour
    expect = np.where(
        (h >= 7) & (h < 15), "DAY", np.where((h >= 15) & (h < 23), "EVENING", "MIDNIGHT")
    )
    assert (rows["SHIFT"].to_numpy() == expect).all()
    assert rows["CCN"].is_unique
    assert set(rows["METHOD"]) <= {"GUN", "KNIFE", "OTHERS"}
    violent = rows["OFFENSE"].isin(["ROBBERY", "ASSAULT W/DANGEROUS WEAPON", "HOMICIDE"])
    assert (rows.loc[violent, "METHOD"] == "GUN").mean() > 0.3
    assert (rows.loc[~violent, "METHOD"] == "OTHERS").mean() > 0.95


def test_profiles_offense_mix_and_self_excitation() -> None:
    """A year: DC's offense mix, an afternoon/evening peak, and offspring ≈ branching ratio."""
    ev = simulate(_params(end="2024-12-31", mean_daily_incidents=30.0))
    n = len(ev)
    assert 0.85 * 30 * 366 < n < 1.15 * 30 * 366
    mix = pd.Series(DC2024_OFFENSE_COUNTS, dtype=float)
    mix /= mix.sum()
    got = ev["offense"].value_counts(normalize=True).reindex(mix.index, fill_value=0)
    assert (got - mix).abs().max() < 0.02
    hour = ev["time_utc"].dt.tz_convert("America/New_York").dt.hour
    assert hour.between(12, 19).mean() > 1.5 * hour.between(2, 7).mean() * (8 / 6)
    offspring = (ev["generation"] > 0).mean()
    assert 0.25 < offspring < 0.35  # stationary share of triggered events = branching ratio

    # triggered events follow their parents closely: more same-block repeats within
    # 3 days than if the times were shuffled
    def repeats(times: pd.Series) -> int:
        df = pd.DataFrame({"b": ev["block"], "t": times.to_numpy()}).sort_values(["b", "t"])
        gap = df.groupby("b")["t"].diff().dt.total_seconds()
        return int((gap < 3 * 86400).sum())

    shuffled = ev["time_utc"].sample(frac=1.0, random_state=0).reset_index(drop=True)
    assert repeats(ev["time_utc"]) > 1.05 * repeats(shuffled)


def test_bad_parameters_are_refused_with_every_problem() -> None:
    with pytest.raises(SynthParamsError) as err:
        simulate(_params(bbox=(1, 1, 0, 0), branching_ratio=1.2))
    assert "bbox" in str(err.value) and "branching_ratio" in str(err.value)


def test_cli_synth_on_a_built_scenario(synthetic_build: Path, tmp_path: Path) -> None:
    out = tmp_path / "synth.csv"
    rc = patrol(
        ["data", "synth", "--scenario-dir", str(synthetic_build), "--start", "2024-10-01",
         "--end", "2024-10-14", "--seed", "0", "--out", str(out)]
    )  # fmt: skip
    assert rc == 0
    rows = pd.read_csv(out, dtype=str, keep_default_na=False)
    assert list(rows.columns) == MPD_COLUMNS
    meta = json.loads((tmp_path / "synth.params.json").read_text())
    assert meta["rows"] == len(rows) and meta["seed"] == 0
    # locations are the net's edge mid-points (block centroids)
    net = next(synthetic_build.glob("*.net.xml"))
    blocks = block_points_from_net(net)
    pts = rows[["LONGITUDE", "LATITUDE"]].astype(float).to_numpy()
    d = np.abs(pts[:, None, :] - blocks[None, :, :]).sum(axis=2).min(axis=1)
    assert d.max() < 1e-6


def test_planted_hotspots_put_the_incidents_where_the_recipe_says() -> None:
    """A recipe's hotspots (dx/dy from the centre) replace the random ones."""
    planted = [{"dx_m": -450, "dy_m": 350, "sigma_m": 150, "weight": 3.0},
               {"dx_m": 500, "dy_m": -450, "sigma_m": 150, "weight": 1.0}]  # fmt: skip
    p = _params(planted_hotspots=planted, hotspot_weight=0.9, branching_ratio=0.0)
    ev = simulate(p)
    assert len(p.hotspots) == 2 and p.hotspots[0]["weight"] == pytest.approx(0.75)
    cx, cy = (BBOX[0] + BBOX[2]) / 2, (BBOX[1] + BBOX[3]) / 2
    west_north = ((ev["lon"] < cx) & (ev["lat"] > cy)).mean()
    east_south = ((ev["lon"] > cx) & (ev["lat"] < cy)).mean()
    assert west_north > 2 * east_south > 0.1
