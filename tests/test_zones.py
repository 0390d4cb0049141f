"""Zones: H3 over a scenario's net, admin polygons, adjacency for the forecaster."""

from __future__ import annotations

from pathlib import Path

import h3
import numpy as np
import pandas as pd
import pytest

from experiments.cli import main as patrol
from forecasting.space.net_geometry import read_net, sample_edges
from forecasting.space.zones import (
    ZoneError,
    Zones,
    admin_zones,
    city_outline,
    h3_zones_for_net,
    h3_zones_for_polygon,
)


def _net(synthetic_build: Path):
    return read_net(next(synthetic_build.glob("*.net.xml")))


def test_h3_zones_cover_every_piece_of_road(synthetic_build: Path) -> None:
    net = _net(synthetic_build)
    zones = h3_zones_for_net(net, res=9)
    s = sample_edges(net, spacing_m=5.0)
    lon, lat = net.xy_to_lonlat(s.x, s.y)
    assert all(z is not None for z in zones.assign(lon, lat))
    # ~1.9 x 1.9 km at res 9 (0.105 km² cells): a few dozen cells
    assert 30 <= len(zones.zone_ids) <= 80
    assert np.allclose(zones.gdf["area_km2"], 0.105, rtol=0.1)
    assert all(h3.get_resolution(z) == 9 for z in zones.zone_ids)


def test_hex_adjacency_is_symmetric_h3_neighbours(synthetic_build: Path) -> None:
    zones = h3_zones_for_net(_net(synthetic_build), res=9)
    adj = zones.adjacency()
    assert (adj != adj.T).nnz == 0
    assert adj.diagonal().sum() == 0
    ids = zones.zone_ids
    rows, cols = adj.nonzero()
    assert all(h3.grid_distance(ids[i], ids[j]) == 1 for i, j in zip(rows, cols, strict=True))
    assert adj.sum(axis=1).max() <= 6
    # road adjacency: only zones a drivable edge actually connects, a subset of hex neighbours
    roads = zones.adjacency(method="roads", net=_net(synthetic_build))
    assert roads.nnz > 0 and (roads.multiply(adj) != roads).nnz == 0


def test_zones_save_and_load(tmp_path: Path, synthetic_build: Path) -> None:
    zones = h3_zones_for_net(_net(synthetic_build), res=8)
    back = Zones.load(zones.save(tmp_path / "z.parquet"))
    assert back.kind == "h3" and back.h3_res == 8 and back.zone_ids == zones.zone_ids


@pytest.mark.realdata
def test_dc_wards_assign_like_the_files_own_ward_field(data: Path) -> None:
    wards = admin_zones("dc", "ward", data_dir=data)
    assert wards.zone_ids == [str(i) for i in range(1, 9)]
    rows = pd.read_csv(data / "dc/crime/dc_crime_incidents_2024.csv.gz", dtype=str,
                       keep_default_na=False)  # fmt: skip
    rows = rows[rows["LATITUDE"] != ""]
    got = wards.assign(rows["LONGITUDE"].astype(float), rows["LATITUDE"].astype(float))
    # ~2.5 % differ: block centroids on the border streets (Florida Ave, North Capitol St)
    # that MPD assigns to the other side
    assert (got == rows["WARD"].to_numpy()).mean() > 0.97
    adj = wards.adjacency_table()
    pairs = set(zip(adj["zone_a"], adj["zone_b"], strict=True))
    assert ("1", "2") in pairs and ("2", "1") in pairs  # Wards 1 and 2 share a border
    assert ("3", "8") not in pairs  # north-west and far south-east do not


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("city", "level", "n"),
    [("dc", "psa", 57), ("dc", "neighborhood_cluster", 46), ("seattle", "beat", 54),
     ("seattle", "mcpp", 58)],
)  # fmt: skip
def test_admin_layers(data: Path, city: str, level: str, n: int) -> None:
    zones = admin_zones(city, level, data_dir=data)
    assert len(zones.zone_ids) == n
    adj = zones.adjacency()
    assert (adj != adj.T).nnz == 0 and adj.diagonal().sum() == 0
    assert (np.asarray(adj.sum(axis=1)).ravel() > 0).mean() > 0.9  # few islands


@pytest.mark.realdata
def test_h3_over_the_dc_outline(data: Path) -> None:
    outline = city_outline("dc", data_dir=data)
    zones = h3_zones_for_polygon(outline, res=8)
    assert 177 < zones.gdf["area_km2"].sum() < 1.3 * 177  # DC is about 177 km²; cells overlap it
    # every point of the outline lies in some cell: no incident in DC is left out
    pts = np.asarray(outline.geoms[0].exterior.coords if hasattr(outline, "geoms")
                     else outline.exterior.coords)  # fmt: skip
    assert all(z is not None for z in zones.assign(pts[:, 0], pts[:, 1]))


def test_unknown_layer_names_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(ZoneError, match="dc:ward"):
        admin_zones("dc", "precinct_2030", data_dir=tmp_path)


def test_cli_zones_writes_zones_and_adjacency(synthetic_build: Path, tmp_path: Path) -> None:
    rc = patrol(["data", "zones", "--scenario-dir", str(synthetic_build), "--out", str(tmp_path),
                 "--adjacency", "roads"])  # fmt: skip
    assert rc == 0
    zones = Zones.load(tmp_path / "zones.parquet")
    adj = pd.read_parquet(tmp_path / "zone_adjacency.parquet")
    assert set(adj["zone_a"]) <= set(zones.zone_ids) and len(adj) > 0
