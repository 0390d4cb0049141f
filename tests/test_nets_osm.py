"""OSM scenarios from the shared Seattle extracts: small boxes fast, full downtown slow."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml
from testkit import need

from patrol_sim.risk import write_uniform_edge_risk

OSM_DIR = "seattle/network/osm"
DOWNTOWN_GZ = f"{OSM_DIR}/seattle_osm_downtown_telenav_2020_clean.osm.gz"
DOWNTOWN_PBF = f"{OSM_DIR}/seattle_osm_downtown_telenav_2020.osm.pbf"
# A few hundred metres of downtown Seattle: 3rd-5th Ave around Pike/Pine.
SMALL_BBOX = (-122.3420, 47.6080, -122.3360, 47.6120)

pytestmark = pytest.mark.realdata


def _need_data(data: Path) -> Path:
    need(data, DOWNTOWN_GZ)
    return data


def run_short_episode(folder: Path, date: str, *, decisions: int, shift: str = "DAY") -> dict:
    """Reset on ``date`` and take the first open slot for ``decisions`` steps."""
    from patrol_sim.env import PatrolEnv

    env = PatrolEnv(folder, dates=[date], shift=shift, incidents="none", k_slots=8)
    try:
        obs, info = env.reset(seed=0)
        steps = 0
        elapsed = 0.0
        ended = False
        for _ in range(decisions):
            mask = obs["action_mask"]
            action = int(np.flatnonzero(mask)[0])
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            elapsed += info["elapsed_s"]
            if terminated or truncated:
                ended = bool(truncated)
                break
        return {"steps": steps, "elapsed_s": elapsed, "shift_ended": ended, **env.episode_metrics()}
    finally:
        env.close()


@pytest.fixture(scope="module")
def small_seattle(tmp_path_factory: pytest.TempPathFactory, data: Path) -> Path:
    from sumo_nets import osm

    _need_data(data)
    out = tmp_path_factory.mktemp("sea") / "sea-small"
    recipe = yaml.safe_load(
        (Path(osm.__file__).parent / "seattle-downtown" / "recipe.yaml").read_text()
    )
    recipe["traffic"] = {"mode": "random", "peak_density": 4.0}
    recipe["min_scc_share"] = 0.5  # a small box cuts streets: islands at its edges
    osm.build_from_file(
        data / DOWNTOWN_GZ,
        name="sea-small",
        bbox=SMALL_BBOX,
        out_dir=out,
        data_dir=data,
        seed=3,
        recipe=recipe,
    )
    return out


def test_small_seattle_build_is_a_complete_scenario(small_seattle: Path) -> None:
    doc = yaml.safe_load((small_seattle / "scenario.yaml").read_text())
    assert doc["city"] == "seattle" and doc["timezone"] == "America/Los_Angeles"
    assert doc["date_window"] == {"start": "2021-01-01", "end": "2021-12-31"}
    for f in [doc["sumocfg"], doc["net"], *doc["routes"], *doc["additional"], "README.md"]:
        assert (small_seattle / f).exists(), f
    report = json.loads((small_seattle / "network_report.json").read_text())
    assert 20 <= report["junctions"] <= 400
    assert report["largest_scc_share"] == 1.0
    assert report["vehicles"] > 50
    readme = (small_seattle / "README.md").read_text()
    assert "© OpenStreetMap contributors" in readme and "ODbL" in readme
    # The net is georeferenced and lies in the box.
    import sumolib

    net = sumolib.net.readNet(str(small_seattle / doc["net"]))
    lon, lat = net.convertXY2LonLat(*[(a + b) / 2 for a, b in zip(*_corners(net), strict=True)])
    assert SMALL_BBOX[0] - 0.003 < lon < SMALL_BBOX[2] + 0.003
    assert SMALL_BBOX[1] - 0.003 < lat < SMALL_BBOX[3] + 0.003
    # Zones are polygons sumo-gui can show, stations sit on lanes of the net.
    polys = ET.parse(small_seattle / "zones.poly.xml").getroot().findall("poly")
    assert polys
    lanes = {ln.getID() for e in net.getEdges() for ln in e.getLanes()}
    for pa in ET.parse(small_seattle / "patrol.add.xml").getroot().iter("parkingArea"):
        assert pa.get("lane") in lanes


def _corners(net) -> tuple[tuple[float, float], tuple[float, float]]:
    xmin, ymin, xmax, ymax = net.getBoundary()
    return (xmin, ymin), (xmax, ymax)


def test_rebuild_gives_identical_files(small_seattle: Path, tmp_path: Path, data: Path) -> None:
    from sumo_nets import osm

    _need_data(data)
    recipe = yaml.safe_load(
        (Path(osm.__file__).parent / "seattle-downtown" / "recipe.yaml").read_text()
    )
    recipe["traffic"] = {"mode": "random", "peak_density": 4.0}
    recipe["min_scc_share"] = 0.5  # a small box cuts streets: islands at its edges
    again = tmp_path / "sea-small"
    osm.build_from_file(
        data / DOWNTOWN_GZ, name="sea-small", bbox=SMALL_BBOX, out_dir=again, data_dir=data,
        seed=3, recipe=recipe,
    )  # fmt: skip
    for f in sorted(p.name for p in small_seattle.iterdir() if p.is_file()):
        a = _strip_generated((small_seattle / f).read_text())
        b = _strip_generated((again / f).read_text())
        assert a == b, f"{f} differs between two builds"


def _strip_generated(text: str) -> str:
    """Drop SUMO's header comment (generated on …, options with temp paths)."""
    return re.sub(r"<!-- generated on .*?-->", "", text, flags=re.DOTALL)


def test_pbf_gives_the_same_network_as_osm_xml(tmp_path: Path, data: Path) -> None:
    from sumo_nets import osm, prune

    _need_data(data)
    nets = {}
    for label, rel in [("gz", DOWNTOWN_GZ), ("pbf", DOWNTOWN_PBF)]:
        xml = tmp_path / f"{label}.osm"
        summary = osm.read_osm(data / rel, bbox=SMALL_BBOX, xml_out=xml)
        assert summary.road_ways_in_bbox > 10
        net = tmp_path / f"{label}.net.xml"
        osm.netconvert_osm(xml, net, bbox=SMALL_BBOX)
        nets[label], _ = prune.largest_scc(net, vclass="authority")
    assert nets["gz"] == nets["pbf"] and len(nets["gz"]) > 25


def test_buildings_roundabouts_and_real_fuel_stations(tmp_path: Path, data: Path) -> None:
    """Montlake has buildings and a roundabout; the slip-lane extract has two fuel stations."""
    from sumo_nets import osm

    _need_data(data)
    rb = osm.build_from_file(
        data / OSM_DIR / "seattle_osm_montlake_roundabout.osm",
        name="montlake", bbox=None, out_dir=tmp_path / "montlake", data_dir=data, seed=0,
        recipe={"traffic": {"mode": "random", "peak_density": 2.0, "routed": False},
                "min_scc_share": 0.3},
    )  # fmt: skip
    folder = rb.parent
    doc = yaml.safe_load(rb.read_text())
    assert "buildings.poly.xml" in doc["additional"]
    assert len(ET.parse(folder / "buildings.poly.xml").getroot().findall("poly")) > 10
    cfg = (folder / "montlake.sumocfg").read_text()
    assert "buildings.poly.xml" in cfg and "zones.poly.xml" in cfg
    # routed: false writes trips that SUMO routes at departure (the dc-city setting).
    rou = (folder / "montlake.rou.xml").read_text()
    assert "<trip " in rou and "<vehicle " not in rou
    assert json.loads((folder / "network_report.json").read_text())["vehicles"] > 10

    fuel = osm.build_from_file(
        data / OSM_DIR / "seattle_osm_slip_lane.osm",
        name="slip", bbox=None, out_dir=tmp_path / "slip", data_dir=data, seed=0,
        recipe={"traffic": {"mode": "random", "peak_density": 2.0}, "min_scc_share": 0.3},
    )  # fmt: skip
    report = json.loads((fuel.parent / "network_report.json").read_text())
    assert report["stations"].startswith("2 real OSM amenity=fuel")


def test_patrol_episode_runs_on_small_seattle(small_seattle: Path, tmp_path: Path) -> None:
    import shutil

    folder = tmp_path / "sea"
    shutil.copytree(small_seattle, folder)
    write_uniform_edge_risk(folder, "2021-03-02")
    res = run_short_episode(folder, "2021-03-02", decisions=25)
    assert res["steps"] >= 10 and res["km"] > 0.5 and res["elapsed_s"] > 30


def test_build_osm_cli_and_report(tmp_path: Path, data: Path) -> None:
    _need_data(data)
    build = tmp_path / "build"
    cmd = [sys.executable, "-m", "experiments.cli", "nets"]
    res = subprocess.run(
        [*cmd, "build-osm", "--osm", str(data / OSM_DIR / "seattle_osm_seattle_triangle.osm"),
         "--name", "triangle", "--build-dir", str(build), "--data-dir", str(data)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    res = subprocess.run(
        [*cmd, "report", "--scenario", "triangle", "--build-dir", str(build),
         "--runs-dir", str(tmp_path / "runs")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = tmp_path / "runs" / "nets" / "triangle"
    assert (out / "triangle.png").stat().st_size > 10_000
    report = json.loads((out / "network_report.json").read_text())
    assert report["junctions"] > 5 and "scc_before_pruning" in report
    assert (out / "run.json").exists()
    assert "junctions" in res.stdout


@pytest.mark.slow
@pytest.mark.timeout(1800)  # a build and a whole 8 h shift
def test_full_seattle_downtown(tmp_path: Path, data: Path) -> None:
    """The recipe build: >= 95 % of edges strongly connected before pruning; an episode runs."""
    from sumo_nets.recipes import build_scenario

    _need_data(data)
    path = build_scenario("seattle-downtown", build=tmp_path, data=data, seed=0)
    report = json.loads((path.parent / "network_report.json").read_text())
    scc = report["scc_before_pruning"]
    assert scc["share"] >= 0.95, scc
    # Junction-to-junction edges (--geometry.remove, no motorways): ~1 700; plain
    # netconvert cuts the same streets into 5 465 edges, a fifth of them under 1 m.
    assert 1400 <= scc["edges_before"] <= 2200
    assert report["junctions"] > 500 and report["edges_shorter_than_5m"] < 100
    write_uniform_edge_risk(path.parent, "2021-06-01")
    res = run_short_episode(path.parent, "2021-06-01", decisions=100_000, shift="EVENING")
    assert res["shift_ended"], res  # the whole 8 h shift, in its background traffic
    assert res["steps"] >= 100 and res["km"] > 20 and res["teleports"] <= 2
