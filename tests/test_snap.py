"""Snapping incidents to drivable SUMO edges, and the KDE shares of edge_zone."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import shapely

from forecasting.space.net_geometry import NetReadError, read_net
from forecasting.space.snap import edge_zone_shares, snap_incidents
from forecasting.space.zones import h3_zones_for_net
from patrol_io.risk_tables import check_edge_zone
from patrol_io.sumo_home import binary, sumo_env

TZ = "America/New_York"
LON0, LAT0, STEP = -76.005, 39.995, 0.0015  # ~128 m x 167 m blocks


def _grid_net(folder: Path, *, n: int = 6, bus_only: tuple[str, ...] = ()) -> Path:
    """A georeferenced n x n two-way grid made by netconvert from lon/lat plain XML."""
    nodes = [f'<node id="n{i}_{j}" x="{LON0 + i * STEP:.6f}" y="{LAT0 + j * STEP:.6f}"/>'
             for i in range(n) for j in range(n)]  # fmt: skip
    edges = []
    for i in range(n):
        for j in range(n):
            for a, b in ((i + 1, j), (i, j + 1)):
                if a < n and b < n:
                    for f, t in ((f"n{i}_{j}", f"n{a}_{b}"), (f"n{a}_{b}", f"n{i}_{j}")):
                        eid = f"{f}-{t}"
                        allow = ' allow="bus"' if eid in bus_only else ""
                        edges.append(f'<edge id="{eid}" from="{f}" to="{t}" numLanes="1"{allow}/>')
    (folder / "g.nod.xml").write_text("<nodes>\n" + "\n".join(nodes) + "\n</nodes>\n")
    (folder / "g.edg.xml").write_text("<edges>\n" + "\n".join(edges) + "\n</edges>\n")
    out = folder / "grid.net.xml"
    subprocess.run(
        [binary("netconvert"), "--node-files", str(folder / "g.nod.xml"), "--edge-files",
         str(folder / "g.edg.xml"), "--proj.utm", "--no-turnarounds", "-o", str(out)],
        check=True, capture_output=True, env=sumo_env(),
    )  # fmt: skip
    return out


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _grid_net(tmp_path_factory.mktemp("grid"), bus_only=("n2_2-n3_2",))


def _incidents(
    lon: np.ndarray, lat: np.ndarray, times: list[str] | pd.DatetimeIndex
) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "incident_id": [f"t:{i}" for i in range(len(lon))],
            "time": pd.DatetimeIndex(pd.to_datetime(times)).tz_localize(TZ).tz_convert("UTC"),
            "lat": lat,
            "lon": lon,
            "severity": np.ones(len(lon)),
        }
    )


def _point_near(
    net, edge_id: str, *, frac: float = 0.5, right_m: float = 0.0
) -> tuple[float, float]:
    """Lon/lat of a point at ``frac`` along an edge, ``right_m`` to its right."""
    i = int(np.flatnonzero(net.edges["edge_id"] == edge_id)[0])
    line = net.lines[i]
    p = line.interpolate(frac, normalized=True)
    q = line.interpolate(min(1.0, frac + 0.01), normalized=True)
    d = np.array([q.x - p.x, q.y - p.y])
    d /= np.linalg.norm(d)
    right = np.array([d[1], -d[0]])
    x, y = np.array([p.x, p.y]) + right * right_m
    lon, lat = net.xy_to_lonlat(np.array([x]), np.array([y]))
    return float(lon[0]), float(lat[0])


def test_read_net_keeps_drivable_edges_and_projection(grid: Path) -> None:
    net = read_net(grid)
    assert len(net.edges) == 2 * 2 * 6 * 5 - 1  # the bus-only edge is not drivable by authority
    assert "n2_2-n3_2" not in set(net.edges["edge_id"])
    x0, y0, x1, y1 = net.bbox_lonlat()
    assert abs(x0 - LON0) < 2e-4 and abs(y0 - LAT0) < 2e-4
    # lon/lat -> net xy -> lon/lat is the identity
    lon, lat = np.array([LON0 + 0.003]), np.array([LAT0 + 0.004])
    back = net.xy_to_lonlat(*net.lonlat_to_xy(lon, lat))
    assert np.allclose(back, (lon, lat), atol=1e-9)


def test_read_net_refuses_a_net_without_georeference(tmp_path: Path) -> None:
    out = tmp_path / "plain.net.xml"
    subprocess.run(
        [binary("netgenerate"), "--grid", "--grid.number", "3", "-o", str(out)],
        check=True, capture_output=True, env=sumo_env(),
    )  # fmt: skip
    with pytest.raises(NetReadError, match="not georeferenced"):
        read_net(out)


def test_each_incident_goes_to_its_nearest_drivable_edge_or_is_counted(grid: Path) -> None:
    net = read_net(grid)
    targets = ["n0_0-n1_0", "n1_0-n0_0", "n3_3-n3_4", "n4_1-n5_1"]
    pts = [_point_near(net, e, frac=0.4, right_m=6.0) for e in targets]  # right-hand lane side
    pts.append(_point_near(net, "n2_2-n2_3", frac=0.5, right_m=50.0))  # block interior, > 40 m
    pts.append((LON0 - 0.05, LAT0 - 0.05))  # kilometres away
    pts.append(_point_near(net, "n3_2-n2_2", frac=0.5, right_m=-3.0))  # beside the bus-only lane
    lon, lat = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
    res = snap_incidents(_incidents(lon, lat, ["2024-01-01"] * len(pts)), net, max_distance_m=40)
    t = res.table
    assert list(t["edge_id"][:4]) == targets
    assert np.allclose(t["distance_m"][:4], 6.0)  # measured to the lane, not the twin
    assert t["status"].tolist()[4:6] == ["too_far", "outside_area"]
    assert t["edge_id"][6] == "n3_2-n2_2"  # never onto an edge the patrol may not drive
    assert res.counts == {"rows": 7, "snapped": 5, "too_far": 1, "outside_area": 1}
    assert res.counts["rows"] == sum(v for k, v in res.counts.items() if k != "rows")


def test_shares_follow_the_incidents_and_sum_to_one(grid: Path) -> None:
    net = read_net(grid)
    zones = h3_zones_for_net(net, res=9)
    hot = "n2_3-n3_3"
    pts = [_point_near(net, hot, frac=0.5, right_m=1.0)] * 30
    lon, lat = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
    inc = _incidents(lon, lat, pd.date_range("2024-02-01", periods=30, freq="D"))
    ez = edge_zone_shares(net, zones, inc, fit_start=pd.Timestamp("2024-01-01", tz=TZ),
                          fit_end=pd.Timestamp("2024-06-01", tz=TZ))  # fmt: skip
    check_edge_zone(ez)
    assert set(ez["edge_id"]) == set(net.edges["edge_id"])  # every drivable edge is in a zone
    hot_zone = zones.assign(lon[:1], lat[:1])[0]
    in_zone = ez[ez["zone_id"] == hot_zone].set_index("edge_id")["share"]
    assert in_zone.idxmax() in (hot, "n3_3-n2_3")  # the block's two directions share it
    assert in_zone[[hot, "n3_3-n2_3"]].sum() > 0.6
    # a zone without history gets length shares (sum 1, proportional to road length)
    quiet = ez[ez["zone_id"] != hot_zone].groupby("zone_id")["share"]
    assert np.allclose(quiet.sum(), 1.0)


def test_no_share_uses_incidents_outside_the_fit_range(grid: Path) -> None:
    """Moving every incident outside [fit_start, fit_end] elsewhere must not change a share."""
    net = read_net(grid)
    zones = h3_zones_for_net(net, res=9)
    rng = np.random.default_rng(0)
    train = [
        _point_near(net, "n1_1-n1_2", frac=rng.uniform(0.2, 0.8), right_m=1.0) for _ in range(40)
    ]
    test_a = [_point_near(net, "n4_4-n4_3", frac=0.5, right_m=1.0)] * 40
    test_b = [_point_near(net, "n1_1-n2_1", frac=0.5, right_m=1.0)] * 40
    t_train = pd.date_range("2024-01-05", periods=40, freq="D")
    t_test = pd.date_range("2024-07-01", periods=20, freq="D").append(
        pd.date_range("2023-11-01", periods=20, freq="D")  # and some before fit_start
    )

    def shares(test_pts: list[tuple[float, float]], fit_start: str, fit_end: str) -> pd.DataFrame:
        pts = train + test_pts
        lon, lat = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
        inc = _incidents(lon, lat, t_train.append(t_test))
        return edge_zone_shares(net, zones, inc, fit_start=pd.Timestamp(fit_start, tz=TZ),
                                fit_end=pd.Timestamp(fit_end, tz=TZ))  # fmt: skip

    a, b = shares(test_a, "2024-01-01", "2024-06-30"), shares(test_b, "2024-01-01", "2024-06-30")
    pd.testing.assert_frame_equal(a, b)
    # and the test has power: with the other months inside the fit the shares move
    for lo, hi in (("2024-01-01", "2024-12-31"), ("2023-10-01", "2024-06-30")):
        assert not shares(test_a, lo, hi).equals(shares(test_b, lo, hi))


@pytest.mark.realdata
def test_seattle_incidents_onto_the_downtown_osm_net(data: Path, tmp_path: Path) -> None:
    """Real block-level locations: most snap within metres; far ones are counted."""
    from forecasting.incidents.ingest import ingest

    net_path = tmp_path / "sea.net.xml"
    subprocess.run(
        [binary("netconvert"), "--osm-files",
         str(data / "seattle/network/osm/seattle_osm_downtown_telenav_2020_clean.osm.gz"),
         "--keep-edges.by-vclass", "passenger", "--remove-edges.isolated", "--proj.utm",
         "-o", str(net_path)],
        check=True, capture_output=True, env=sumo_env(),
    )  # fmt: skip
    net = read_net(net_path)
    inc = ingest("seattle", [data / "seattle/crime/seattle_spd_crime_data_2021.csv.gz"],
                 data_dir=data).incidents  # fmt: skip
    inc = inc.to_pandas() if hasattr(inc, "to_pandas") else inc
    res = snap_incidents(inc, net)  # (its speed belongs in a bench, not in a test)
    c = res.counts
    assert c["rows"] == len(inc) == c["snapped"] + c["too_far"] + c["outside_area"]
    assert c["snapped"] > 10_000
    assert res.snapped["distance_m"].median() < 15
    # the area test: a snapped incident lies inside the net's hull (buffered)
    hull = net.area_polygon_xy(buffer_m=60)
    s = res.snapped
    assert shapely.contains_xy(hull, s["x"], s["y"]).all()
