"""DC scenarios from DC's street blocks + DDOT major roads + AADT counts."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from testkit import need

from patrol_sim.risk import write_uniform_edge_risk

# Farragut Square / K-H-I streets NW: one-way H and I St, two-way K St, 16th and 17th.
SMALL_BBOX = [-77.0420, 38.8990, -77.0340, 38.9035]

pytestmark = pytest.mark.realdata


def _need_data(data: Path) -> Path:
    from sumo_nets import dc_gis

    need(data, dc_gis.BLOCKS_FILE)
    return data


def _edge_params(net_file: Path) -> dict[str, dict[str, str]]:
    """The ``dc.*`` params of every edge that has some (e.g. ``dc.roadwaysegid``)."""
    import xml.etree.ElementTree as ET

    out: dict[str, dict[str, str]] = {}
    for _, el in ET.iterparse(net_file):
        if el.tag == "edge" and el.get("function") != "internal":
            params = {p.get("key", ""): p.get("value", "") for p in el.findall("param")}
            if params:
                out[el.get("id", "")] = params
            el.clear()
    return out


def _recipe(name: str) -> dict:
    from sumo_nets import dc_gis

    path = Path(dc_gis.__file__).parent / name / "recipe.yaml"
    return yaml.safe_load(path.read_text())


@pytest.fixture(scope="module")
def small_dc(tmp_path_factory: pytest.TempPathFactory, data: Path) -> Path:
    from sumo_nets import dc_gis

    _need_data(data)
    recipe = _recipe("dc-downtown")
    recipe.update(name="dc-small", bbox=SMALL_BBOX, min_scc_share=0.5)
    recipe["traffic"] = {**recipe["traffic"], "candidates": 1500}
    out = tmp_path_factory.mktemp("dc") / "dc-small"
    dc_gis.build(recipe, out_dir=out, data_dir=data, seed=1)
    return out


def test_one_way_major_segment_is_one_edge_two_way_is_two(small_dc: Path, data: Path) -> None:
    """The DDOT DIRECTIONALITY decides: one-way -> one edge, in the travel direction."""
    import geopandas as gpd
    import sumolib
    from shapely.geometry import Point

    from sumo_nets import dc_gis

    net_file = small_dc / "dc-small.net.xml"
    net = sumolib.net.readNet(str(net_file))
    params = _edge_params(net_file)
    ids = set(params)
    major = gpd.read_file(_need_data(data) / dc_gis.MAJOR_FILE).set_index("ROADWAYSEGID")
    one_way = two_way = 0
    for eid, p in params.items():
        if "dc.roadwaysegid" not in p:
            continue
        base = eid.lstrip("-")
        both = base in ids and f"-{base}" in ids
        if p["dc.directionality"] == "Two way":
            assert both, f"{eid}: two-way major road but only one direction built"
            two_way += 1
            continue
        assert not both, f"{eid}: one-way major road ({p['dc.directionality']}) built both ways"
        one_way += 1
        # Travel direction: from-node to to-node must run the way DDOT says.
        seg = major.loc[int(p["dc.roadwaysegid"])].geometry
        seg = seg.geoms[0] if seg.geom_type == "MultiLineString" else seg
        e = net.getEdge(eid)
        a = seg.project(Point(net.convertXY2LonLat(*e.getFromNode().getCoord())))
        z = seg.project(Point(net.convertXY2LonLat(*e.getToNode().getCoord())))
        digitized = z > a
        want = p["dc.directionality"] == dc_gis.DIRECTION_DIGITIZED
        assert digitized == want, f"{eid} runs against {p['dc.directionality']}"
    assert one_way >= 4 and two_way >= 4, (one_way, two_way)


def test_small_dc_report_and_count_fit(small_dc: Path) -> None:
    report = json.loads((small_dc / "network_report.json").read_text())
    for key in ("junctions", "edges", "km_centreline", "one_way_share", "largest_scc_share"):
        assert key in report
    assert report["junctions"] > 15 and report["edges"] > 40
    assert 0.0 < report["one_way_share"] < 0.6
    fixes = report["source_fixes"]
    assert fixes["blocks_in"] > 20 and fixes["major_matched_blocks"] > 10
    assert {"zero_length_removed", "duplicates_removed", "loops_split"} <= set(fixes)
    fit = json.loads((small_dc / "count_fit.json").read_text())
    assert fit["counted_edges"] > 20
    # the usual calibration criterion (GEH < 5 on >= 85 % of the counts); seeds 1-3 give 96-98 %
    assert fit["geh_lt5_share"] >= 0.85, fit["geh_lt5_share"]
    assert fit["geh_median"] < 2.0, fit["geh_median"]
    # below scale 1.0 the same routes are also scored against the counts as counted
    vs = fit["vs_unscaled_counts"]
    assert vs["achieved_vehicle_passes_day"] == fit["achieved_vehicle_passes_day"]
    ratio = vs["target_vehicle_passes_day"] / fit["target_vehicle_passes_day"]
    assert ratio == pytest.approx(1 / fit["scale"], rel=0.01)
    assert vs["geh_lt5_share"] < fit["geh_lt5_share"]
    # The per-edge fit is GEH on daily totals; targets come from the AADT file.
    row = next(iter(fit["per_edge"].values()))
    assert {"target_day", "achieved_day", "geh_mean_hour"} <= set(row)
    assert (small_dc / "counts.edgedata.xml").exists()
    doc = yaml.safe_load((small_dc / "scenario.yaml").read_text())
    assert doc["city"] == "dc" and doc["timezone"] == "America/New_York"
    assert doc["date_window"] == {"start": "2024-10-01", "end": "2024-12-31"}
    readme = (small_dc / "README.md").read_text()
    assert "DC Open Data" in readme and "AADT" in readme


def test_background_covers_32_hours_with_a_profile(small_dc: Path) -> None:
    from sumo_nets.demand import iter_vehicle_routes

    departs = np.array([d for d, _ in iter_vehicle_routes(small_dc / "dc-small.rou.xml")])
    assert departs.min() < 3600 and departs.max() > 31 * 3600
    per_hour = np.bincount((departs // 3600).astype(int), minlength=32)
    assert per_hour[17] > 3 * per_hour[3]  # evening peak vs. night


def test_rebuild_gives_identical_routes(small_dc: Path, tmp_path: Path, data: Path) -> None:
    from sumo_nets import dc_gis

    recipe = _recipe("dc-downtown")
    recipe.update(name="dc-small", bbox=SMALL_BBOX, min_scc_share=0.5)
    recipe["traffic"] = {**recipe["traffic"], "candidates": 1500}
    again = tmp_path / "dc-small"
    dc_gis.build(recipe, out_dir=again, data_dir=_need_data(data), seed=1)
    for name in ("dc-small.rou.xml", "count_fit.json", "patrol.add.xml", "scenario.yaml"):
        assert (again / name).read_text() == (small_dc / name).read_text(), name


def test_patrol_episode_runs_on_small_dc(small_dc: Path, tmp_path: Path) -> None:
    from patrol_sim.env import PatrolEnv

    folder = tmp_path / "dc"
    shutil.copytree(small_dc, folder)
    write_uniform_edge_risk(folder, "2024-10-08")
    env = PatrolEnv(folder, dates=["2024-10-08"], shift="EVENING", incidents="none", k_slots=8)
    try:
        obs, _ = env.reset(seed=0)
        steps = 0
        for _ in range(25):
            obs, _, term, trunc, _ = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
            steps += 1
            if term or trunc:
                break
        assert steps >= 10 and env.episode_metrics()["km"] > 0.5
    finally:
        env.close()


_REROUTING_PROBE = """
import sys, libsumo as t
from patrol_io.sumo_home import binary
t.start([binary("sumo"), "-c", sys.argv[1], "--begin", "61200", "--no-step-log", "true"])
for _ in range(60):
    t.simulationStep()
bg = t.vehicle.getIDList()[0]
t.route.add("patrol_route", [t.vehicle.getRoute(bg)[-1]])
t.vehicle.add("patrol", "patrol_route", typeID=sys.argv[2])
t.simulationStep()
print("routing-algorithm", t.simulation.getOption("routing-algorithm"))
for v in (bg, "patrol"):
    try:
        print(v, t.vehicle.getParameter(v, "device.rerouting.period"))
    except t.TraCIException:
        print(v, "none")
t.close()
"""


def test_background_reroutes_and_the_patrol_does_not(small_dc: Path) -> None:
    """The recipe's rerouting period reaches SUMO for background vehicles, not the patrol;
    its routing options reach SUMO through the .sumocfg."""
    import subprocess
    import sys

    from patrol_io.vehicle import PATROL_VTYPE

    period = _recipe("dc-downtown")["traffic"]["rerouting_period_s"]
    cfg = small_dc / "dc-small.sumocfg"
    done = subprocess.run(
        [sys.executable, "-c", _REROUTING_PROBE, str(cfg), PATROL_VTYPE],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    lines = dict(line.split() for line in done.stdout.splitlines()[-3:])
    routing = _recipe("dc-downtown")["traffic"]["routing"]
    assert lines.pop("routing-algorithm") == routing["routing-algorithm"], done.stdout
    assert lines.pop("patrol") == "none", done.stdout  # the env routes the patrol itself
    assert [float(v) for v in lines.values()] == [period], done.stdout


@pytest.fixture(scope="module")
def dc_downtown(tmp_path_factory: pytest.TempPathFactory, data: Path) -> Path:
    """The dc-downtown recipe built whole (scenario.yaml's path)."""
    from sumo_nets.recipes import build_scenario

    build = tmp_path_factory.mktemp("dc-downtown")
    return build_scenario("dc-downtown", build=build, data=_need_data(data), seed=0)


@pytest.mark.slow
@pytest.mark.timeout(1800)  # a build and two hours of a shift
def test_full_dc_downtown(dc_downtown: Path) -> None:
    from patrol_sim.env import PatrolEnv

    path = dc_downtown
    report = json.loads((path.parent / "network_report.json").read_text())
    assert report["scc_before_pruning"]["share"] >= 0.95
    assert report["junctions"] > 500 and report["traffic_lights"] > 100
    assert report["count_fit"]["geh_lt5_share"] >= 0.85
    assert report["source_fixes"]["class_from_street_blocks"] > 50
    write_uniform_edge_risk(path.parent, "2024-11-05")
    env = PatrolEnv(path.parent, dates=["2024-11-05"], shift="DAY", incidents="none", k_slots=8)
    try:
        obs, _ = env.reset(seed=0)
        # 300 decisions (about 2 simulated hours) in the calibrated traffic: a whole 8 h
        # shift among ~1 000 background vehicles takes over 10 min on 2 shared cores.
        for _ in range(300):
            obs, _, term, trunc, _ = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
            if term or trunc:
                break
        metrics = env.episode_metrics()
        assert not term, metrics  # neither lost nor out of fuel
        assert metrics["decisions"] >= 100 and metrics["km"] > 5 and metrics["teleports"] <= 2
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_dc_downtown_evening_peak_half_hour_without_gridlock(dc_downtown: Path) -> None:
    """17:00-17:30 of the recipe's traffic (its scale, 0.5 of the counts) keeps moving.

    The recipe of the last stop (0.25, right-before-left crossings, fixed signals, no
    rerouting) had 73 % of its vehicles halted after its first half hour (docs/networks.md).
    """
    import subprocess
    import xml.etree.ElementTree as ET

    from patrol_io.sumo_home import binary, sumo_env

    folder = dc_downtown.parent
    cmd = [binary("sumo"), "-c", str(folder / "dc-downtown.sumocfg"), "--begin", "61200",
           "--end", "63000", "--no-step-log", "true", "--no-warnings", "true",
           "--summary-output", str(folder / "summary.xml"),
           "--statistic-output", str(folder / "stats.xml")]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, env=sumo_env())
    last = ET.parse(folder / "summary.xml").getroot()[-1].attrib
    running, halting, waiting = (int(last[k]) for k in ("running", "halting", "waiting"))
    inserted = int(last["inserted"])
    teleports = int(ET.parse(folder / "stats.xml").getroot().find("teleports").get("total"))
    assert inserted > 10_000  # the peak's demand came in
    assert halting / running < 0.4, last
    assert waiting < 0.01 * inserted, last  # the boundary takes what arrives
    assert teleports < 0.005 * inserted, teleports


@pytest.mark.slow
@pytest.mark.timeout(1800)  # a city-wide build
def test_dc_city_builds(tmp_path: Path, data: Path) -> None:
    from sumo_nets.recipes import build_scenario

    path = build_scenario("dc-city", build=tmp_path, data=_need_data(data), seed=0)
    report = json.loads((path.parent / "network_report.json").read_text())
    assert report["scc_before_pruning"]["share"] >= 0.95
    assert report["junctions"] > 7000 and report["km_centreline"] > 1500


def test_unmatched_block_takes_its_streets_class_when_most_of_the_street_is_major() -> None:
    """The buffer match misses some arterial blocks; their street's other blocks type them."""
    from sumo_nets.dc_gis import Block, inherit_street_class

    def block(i: int, name: str, major: bool) -> Block:
        b = Block(street_id=i, name=name, coords=[(0.0, 0.0), (0.0, 1.0)], length_m=100.0)
        if major:
            b.edge_type = "dc.principal_arterial"
            b.major = {"directionality": "One Way (Digitizing direction)"}
            b.forward, b.backward = True, False
        return b

    mass = [block(i, "MASSACHUSETTS AVE NW", major=i < 4) for i in range(6)]  # 4 of 6 major
    q_st = [block(10 + i, "Q ST NW", major=i == 0) for i in range(6)]  # 1 of 6: a crossing
    nameless = [block(20, "", major=False)]
    edges = mass + q_st + nameless
    assert inherit_street_class(edges, min_share=1 / 3) == 2
    assert [b.edge_type for b in mass] == ["dc.principal_arterial"] * 6
    assert [b.class_from_street for b in mass] == [False] * 4 + [True] * 2
    # the retyped blocks keep both directions (theirs is unknown); the matched keep theirs
    assert all(b.forward and b.backward for b in mass[4:]) and not mass[0].backward
    assert [b.edge_type for b in q_st[1:]] == ["dc.local"] * 5
    assert nameless[0].edge_type == "dc.local"
