"""The fairness experiment: edges and incidents into zones, the GPI's readings, the income layers.

Zone assignment runs on real built networks (the synthetic city's own risk zones; the
Seattle layers on seattle-downtown, checked against sumolib's own projection); the GPI on
hand-made patrols whose answer is known; the income layers on the shared data files.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from experiments import stats
from experiments.study_fairness import (
    CityGeometry,
    FairnessError,
    ZoneLayer,
    city_fairness,
    dc_layers,
    risk_layer,
    seattle_layers,
)
from experiments.study_files import read_summary

PATROL = [sys.executable, "-m", "experiments.cli"]


def test_edges_fall_in_the_synthetic_citys_own_risk_zones(synthetic_build: Path) -> None:
    """Every edge's midpoint lies in one of the risk tables' H3 zones, the one edge_zone names."""
    (layer,) = risk_layer(synthetic_build)
    zone = CityGeometry.read(synthetic_build).edge_zones(layer)
    table = pd.read_parquet(synthetic_build / "risk/edge_zone.parquet")
    named = table.sort_values("share").drop_duplicates("edge_id", keep="last")
    named = named.set_index("edge_id")["zone_id"]
    assert zone.notna().all() and len(zone) == len(named) == 870
    assert (zone.reindex(named.index) == named).mean() > 0.99  # an edge across two cells aside


def _patrol(zone: pd.Series, seconds: dict[str, float]) -> pd.DataFrame:
    """A hand-made patrol: ``seconds`` split evenly over the edges of each zone."""
    rows = []
    for z, total in seconds.items():
        edges = zone.index[zone == z]
        rows += [{"algo": "hand", "run_seed": "", "episode": 0, "edge_id": e,
                  "seconds": total / len(edges)} for e in edges]  # fmt: skip
    return pd.DataFrame(rows)


def test_the_gpi_readings_on_hand_made_patrols(synthetic_build: Path) -> None:
    """Patrol ∝ crime: GPI 0; patrol where no crime is: GPI 1; the plain Ginis by formula."""
    from forecasting.space.net_geometry import read_net

    (layer,) = risk_layer(synthetic_build)
    geo = CityGeometry.read(synthetic_build)
    zone = geo.edge_zones(layer)
    a, b = zone.value_counts().index[:2]  # the two zones with the most edges
    net = read_net(synthetic_build / "synthetic.net.xml")
    x, y = net.edge_midpoints_xy()
    mid = pd.DataFrame({"x": x, "y": y}, index=net.edges["edge_id"])
    # crime: two incidents in zone a, one in zone b, at edge midpoints
    crime = mid.loc[[zone.index[zone == a][0], zone.index[zone == a][1], zone.index[zone == b][0]]]
    incidents = crime.reset_index(drop=True).assign(episode=0)
    low = ZoneLayer("risk_zone", layer.zones, "test", low_income=frozenset({a}))
    fair, gpi, _ = city_fairness(synthetic_build, "synthetic", [low],
                                 _patrol(zone, {a: 200.0, b: 100.0}), incidents)  # fmt: skip
    (g,) = gpi
    n_zones, n_edges = zone.nunique(), len(zone)
    on = int((zone == a).sum() + (zone == b).sum())
    assert g["gpi_lorenz"] == pytest.approx(0.0, abs=1e-12)  # 2/3 and 1/3 of both
    assert g["crime_from"] == "incidents"
    assert g["gini_zones"] == pytest.approx(stats.gini([200, 100] + [0] * (n_zones - 2)))
    per_edge = [200 / (zone == a).sum()] * int((zone == a).sum())
    per_edge += [100 / (zone == b).sum()] * int((zone == b).sum()) + [0] * (n_edges - on)
    assert g["gini_edges"] == pytest.approx(stats.gini(per_edge))
    assert g["low_income_gap"] == pytest.approx(2 / 3 - 2 / 3, abs=1e-12)
    shares = {r["zone_id"]: (r["patrol_share"], r["crime_share"], r["low_income"]) for r in fair}
    assert shares[a] == pytest.approx((2 / 3, 2 / 3, True)) and shares[b][2] is False
    assert len(shares) == n_zones  # every zone that holds an edge, patrolled or not

    # all patrol where there is no crime: the curve runs along the x axis, GPI 1
    c = next(z for z in zone.unique() if z not in (a, b))
    _, (g,), _ = city_fairness(synthetic_build, "synthetic", [low], _patrol(zone, {c: 50.0}),
                               incidents)  # fmt: skip
    assert g["gpi_lorenz"] == pytest.approx(1.0)
    assert g["gini_zones"] == pytest.approx((n_zones - 1) / n_zones)
    k = int((zone == c).sum())
    assert g["gini_edges"] == pytest.approx(1 - k / n_edges)  # equal time on k of n edges
    assert g["low_income_gap"] == pytest.approx(0 - 2 / 3)


def test_without_incidents_crime_is_the_scenarios_edge_risk(synthetic_build: Path) -> None:
    (layer,) = risk_layer(synthetic_build)
    zone = CityGeometry.read(synthetic_build).edge_zones(layer)
    none = pd.DataFrame({"episode": [], "x": [], "y": []})
    fair, (g,), notes = city_fairness(synthetic_build, "synthetic", [layer],
                                      _patrol(zone, {zone.iloc[0]: 10.0}), none)  # fmt: skip
    assert g["crime_from"] == "risk" and any("crime from risk" in n for n in notes)
    risk = pd.read_parquet(synthetic_build / "risk/edge_risk.parquet")
    per_zone = risk.groupby("edge_id")["risk"].mean().groupby(zone).sum()
    got = {r["zone_id"]: r["crime"] for r in fair}
    assert got == pytest.approx(per_zone.to_dict())


@pytest.mark.realdata
def test_dc_income_layer_is_the_bottom_quartile_of_block_groups(data: Path) -> None:
    wards, groups = dc_layers(data)
    assert wards.zones.zone_ids == [str(i) for i in range(1, 9)] and wards.low_income is None
    income = pd.read_csv(data / "dc/socioeconomic/dc_acs2016_median_hh_income_by_blockgroup.csv",
                         dtype=str, skiprows=[1])  # fmt: skip
    top_coded = income["HD01_VD01"] == "250,000+"  # ACS's top code: the richest, kept
    value = pd.to_numeric(income["HD01_VD01"].mask(top_coded, "250000"), errors="coerce")
    known = income.loc[value.notna(), "GEO.id2"]  # "-": no estimate, left out
    assert set(groups.zones.zone_ids) <= set(known) and len(groups.zones.zone_ids) > 400
    assert groups.low_income is not None
    assert 0.24 < len(groups.low_income) / len(known) < 0.26
    poorest = income.loc[value.idxmin(), "GEO.id2"]
    richest = income.loc[value.idxmax(), "GEO.id2"]
    assert poorest in groups.low_income and richest not in groups.low_income
    richest5 = set(income.loc[top_coded, "GEO.id2"])
    assert len(richest5) == 5 and richest5 <= set(groups.zones.zone_ids) - groups.low_income


@pytest.mark.realdata
def test_a_source_without_its_column_is_refused_by_file_and_column(data: Path,
                                                                   tmp_path: Path) -> None:  # fmt: skip
    for rel in ("dc/boundaries/dc_wards_2022.geojson",
                "dc/boundaries/dc_census_block_groups_2010.geojson"):  # fmt: skip
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).symlink_to(data / rel)
    bad = tmp_path / "dc/socioeconomic/dc_acs2016_median_hh_income_by_blockgroup.csv"
    bad.parent.mkdir(parents=True)
    bad.write_text("GEO.id,GEO.id2,income\nId,Id2,Income\nx,110010001001,5\n")
    with pytest.raises(FairnessError, match=r"by_blockgroup\.csv: column\(s\) \['HD01_VD01'\]"):
        dc_layers(tmp_path)
    with pytest.raises(FairnessError, match="seattle_police_beats.*not found"):
        seattle_layers(tmp_path)


@pytest.fixture(scope="module")
def seattle_downtown(data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sumo_nets.recipes import build_scenario

    return build_scenario("seattle-downtown", build=tmp_path_factory.mktemp("b"), data=data,
                          seed=0).parent  # fmt: skip


@pytest.mark.realdata
@pytest.mark.slow
def test_seattle_downtown_edges_in_precincts_mcpp_and_tracts(seattle_downtown: Path,
                                                             data: Path) -> None:  # fmt: skip
    """The midpoints, projected by sumolib (the net's own convertXY2LonLat), joined to the raw
    beat polygons by geopandas, give the precinct the module assigns."""
    import geopandas as gpd
    import sumolib

    precinct, mcpp, tracts = seattle_layers(data)
    geo = CityGeometry.read(seattle_downtown)
    net = sumolib.net.readNet(str(seattle_downtown / "seattle-downtown.net.xml"))
    x, y = [], []
    for e in geo.edge_ids:
        shape = np.asarray(net.getEdge(e).getShape())
        seg = np.hypot(*np.diff(shape, axis=0).T)
        k = np.searchsorted(np.cumsum(seg), seg.sum() / 2)  # the segment holding the midpoint
        f = (seg.sum() / 2 - np.cumsum(seg)[k] + seg[k]) / seg[k]
        x.append(shape[k, 0] + f * (shape[k + 1, 0] - shape[k, 0]))
        y.append(shape[k, 1] + f * (shape[k + 1, 1] - shape[k, 1]))
    lonlat = [net.convertXY2LonLat(a, b) for a, b in zip(x, y, strict=True)]
    pts = gpd.GeoDataFrame(geometry=gpd.points_from_xy(*zip(*lonlat, strict=True)), crs=4326)
    beats = gpd.read_file(data / "seattle/boundaries/seattle_police_beats_2018-present.geojson")
    joined = gpd.sjoin(pts, beats[beats["first_precinct"].notna()], predicate="within")
    joined = joined[~joined.index.duplicated()]
    mine = geo.edge_zones(precinct)
    assert (mine.iloc[joined.index].to_numpy() == joined["first_precinct"].to_numpy()).mean() > 0.99
    assert mine.notna().mean() > 0.95 and set(mine.dropna()) <= {"W", "E", "S", "N", "SW"}
    assert mine.value_counts().index[0] == "W"  # downtown Seattle is the West precinct
    assert geo.edge_zones(mcpp).notna().mean() > 0.95 and geo.edge_zones(mcpp).nunique() >= 5
    assert tracts.low_income is not None and geo.edge_zones(tracts).nunique() >= 5


# one learner trained one shift and the risk tour, two held-out shifts of the synthetic city
TINY = {
    "title": "tiny fairness", "analysis": "fairness", "algos": ["ddqn"], "heuristics": ["risk-tour"],
    "claims": [{"claim": "DDQN's Gini policing index is 0.26", "study": "0.26",
                "check": {"measure": "gpi_lorenz", "algo": "ddqn", "value": 0.26}}],
    "budgets": {"quick": {"seeds": 1, "shifts": 1, "episodes": 2,
                          "cities": {"synthetic": {"train": "none", "eval": "none"}}}},
}  # fmt: skip


@pytest.mark.slow
def test_the_fairness_experiment_writes_its_table_and_lorenz_figure(synthetic_build: Path,
                                                                    tmp_path: Path) -> None:  # fmt: skip
    config, runs = tmp_path / "tiny-fairness.yaml", tmp_path / "runs"
    config.write_text(yaml.safe_dump(TINY))
    res = subprocess.run([*PATROL, "experiments", "run", str(config), "--runs-dir", str(runs),
                          "--build-dir", str(synthetic_build.parent.parent), "--jobs", "2"],
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    folder = runs / "experiments" / "tiny-fairness"
    s = read_summary(folder)
    assert "figures/lorenz.png" in [f.path for f in s.figures]
    assert (folder / "figures/lorenz.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (claim,) = s.claims
    assert claim.verdict == "not comparable" and claim.measured.startswith("gpi_lorenz: synthetic")
    table = (folder / "table.md").read_text()
    assert "## Gini policing index per zone layer" in table and "| synthetic | risk_zone |" in table
    with (folder / "gpi.csv").open() as fh:
        gpi = {(r["algo"], r["run_seed"], r["episode"]): r for r in csv.DictReader(fh)}
    assert set(gpi) == {("ddqn", "0", "0"), ("ddqn", "0", "1"), ("risk-tour", "", "0"),
                        ("risk-tour", "", "1")}  # fmt: skip
    # the readings are the evaluation's own seconds per edge, over every edge of the net
    (unit,) = (runs / "experiments/_sweeps").glob("synthetic/*/eval/heuristics")
    times = pd.read_csv(unit / "edge_time.csv", dtype={"edge_id": str})
    n_edges = len(CityGeometry.read(synthetic_build).edge_ids)
    for ep in (0, 1):
        spent = times[(times["policy"] == "risk-tour") & (times["episode"] == ep)]["seconds"]
        whole = np.append(spent.to_numpy(), np.zeros(n_edges - len(spent)))
        assert float(gpi[("risk-tour", "", str(ep))]["gini_edges"]) == pytest.approx(
            stats.gini(whole)
        )
    with (folder / "fairness.csv").open() as fh:
        fair = [r for r in csv.DictReader(fh) if r["algo"] == "risk-tour" and r["episode"] == "0"]
    first = times[(times["policy"] == "risk-tour") & (times["episode"] == 0)]["seconds"].sum()
    assert sum(float(r["patrol_share"]) for r in fair) == pytest.approx(1.0)
    assert sum(float(r["patrol_s"]) for r in fair) == pytest.approx(first)  # no edge outside
