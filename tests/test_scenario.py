"""The synthetic city and scenario validation: real netconvert output, clear errors."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import sumolib
import yaml

from patrol_sim.scenario import ScenarioError, load_scenario
from sumo_nets.recipes import build_scenario


def test_synthetic_city_is_a_georeferenced_mixed_network(synthetic_build: Path) -> None:
    sc = load_scenario(synthetic_build)
    net = sumolib.net.readNet(str(sc.net))
    assert 200 <= len(net.getNodes()) <= 400
    lon, lat = net.convertXY2LonLat(900.0, 900.0)
    assert abs(lat - 40.0) < 0.02 and abs(lon + 76.0) < 0.02
    speeds = {round(e.getSpeed(), 1) for e in net.getEdges()}
    assert len(speeds) >= 3  # arterial / collector / local
    pairs = {(e.getFromNode().getID(), e.getToNode().getID()) for e in net.getEdges()}
    one_way = [p for p in pairs if (p[1], p[0]) not in pairs]
    assert len(one_way) > 50
    tls = [n for n in net.getNodes() if n.getType() == "traffic_light"]
    assert tls
    # every file of the scenario is plain SUMO XML that sumo-gui opens
    cfg = ET.parse(sc.sumocfg).getroot()
    assert cfg.find("input/net-file").get("value") == sc.net.name
    vtype = ET.parse(synthetic_build / "patrol.add.xml").getroot().find("vType")
    assert vtype.get("vClass") == "authority"
    assert float(vtype.find("param[@key='patrol.tank_l']").get("value")) > 0
    assert len(sc.stations) == 2
    n_veh = sum(1 for _ in ET.iterparse(sc.routes[0]) if _[1].tag == "vehicle")
    assert n_veh > 5000


def _strip_header(text: str) -> str:
    return re.sub(r"<!-- generated on .*?-->", "", text, flags=re.S)


def test_rebuild_with_same_seed_gives_identical_files(
    synthetic_build: Path, tmp_path: Path
) -> None:
    again = build_scenario("synthetic", build=tmp_path, seed=0).parent
    for name in ["synthetic.net.xml", "synthetic.rou.xml", "patrol.add.xml", "scenario.yaml"]:
        a = _strip_header((synthetic_build / name).read_text())
        b = _strip_header((again / name).read_text())
        assert a == b, name


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def test_missing_file_is_named(synthetic_copy: Path) -> None:
    (synthetic_copy / "synthetic.rou.xml").unlink()
    with pytest.raises(ScenarioError, match=r"synthetic\.rou\.xml: file missing"):
        load_scenario(synthetic_copy)


def test_missing_scenario_yaml(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no scenario.yaml here"):
        load_scenario(tmp_path)


def test_malformed_xml_gives_file_and_line(synthetic_copy: Path) -> None:
    add = synthetic_copy / "patrol.add.xml"
    _edit(add, "</additional>", "<oops></additional>")
    with pytest.raises(ScenarioError, match=r"patrol\.add\.xml: malformed XML at line \d+"):
        load_scenario(synthetic_copy)


def test_malformed_routes_give_file_line_and_column(synthetic_copy: Path) -> None:
    routes = synthetic_copy / "synthetic.rou.xml"
    text = routes.read_text()
    line = text[: text.rindex("</routes>")].count("\n") + 1
    routes.write_text(text.replace("</routes>", "<trip id=></routes>"))
    with pytest.raises(
        ScenarioError, match=rf"synthetic\.rou\.xml: malformed XML at line {line}, column \d+: not"
    ):
        load_scenario(synthetic_copy)


def test_patrol_type_absent(synthetic_copy: Path) -> None:
    _edit(synthetic_copy / "patrol.add.xml", 'id="patrol_av"', 'id="someone_else"')
    with pytest.raises(ScenarioError, match="patrol vehicle type 'patrol_av' not found"):
        load_scenario(synthetic_copy)


def test_patrol_type_must_be_authority(synthetic_copy: Path) -> None:
    _edit(synthetic_copy / "patrol.add.xml", 'vClass="authority"', 'vClass="passenger"')
    with pytest.raises(ScenarioError, match="must be 'authority'"):
        load_scenario(synthetic_copy)


def test_no_station(synthetic_copy: Path) -> None:
    text = (synthetic_copy / "patrol.add.xml").read_text()
    text = re.sub(r"<parkingArea.*?</parkingArea>", "", text, flags=re.S)
    (synthetic_copy / "patrol.add.xml").write_text(text)
    with pytest.raises(ScenarioError, match="no fuel station"):
        load_scenario(synthetic_copy)


def test_station_on_unknown_lane(synthetic_copy: Path) -> None:
    text = (synthetic_copy / "patrol.add.xml").read_text()
    text = re.sub(r'lane="[^"]+"', 'lane="nowhere_0"', text)
    (synthetic_copy / "patrol.add.xml").write_text(text)
    with pytest.raises(ScenarioError, match="station 'fuel_0' is on lane 'nowhere_0'"):
        load_scenario(synthetic_copy)


def test_no_station_reachable(synthetic_copy: Path) -> None:
    """A start edge in a piece of road cut off from the stations is refused."""
    doc = yaml.safe_load((synthetic_copy / "scenario.yaml").read_text())
    net_path = synthetic_copy / doc["net"]
    # add a detached two-way street far from the grid, and start the patrol there
    text = net_path.read_text()
    island = (
        '    <edge id="island_ab" from="isl_a" to="isl_b" priority="1">\n'
        '        <lane id="island_ab_0" index="0" speed="13.89" length="100.00" shape="5000.00,5000.00 5100.00,5000.00"/>\n'
        "    </edge>\n"
        '    <junction id="isl_a" type="dead_end" x="5000.00" y="5000.00" incLanes="" intLanes="" shape="5000.00,5000.00"/>\n'
        '    <junction id="isl_b" type="dead_end" x="5100.00" y="5000.00" incLanes="island_ab_0" intLanes="" shape="5100.00,5000.00"/>\n'
    )
    text = text.replace("</net>", island + "</net>")
    net_path.write_text(text)
    doc["patrol"]["start_edges"] = ["island_ab"]
    (synthetic_copy / "scenario.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ScenarioError, match="no station reachable from start edge 'island_ab'"):
        load_scenario(synthetic_copy)


def test_unknown_start_edge(synthetic_copy: Path) -> None:
    doc = yaml.safe_load((synthetic_copy / "scenario.yaml").read_text())
    doc["patrol"]["start_edges"] = ["no_such_edge"]
    (synthetic_copy / "scenario.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match="start edge 'no_such_edge' is not a drivable edge"):
        load_scenario(synthetic_copy)


def test_every_problem_is_reported_at_once(synthetic_copy: Path) -> None:
    (synthetic_copy / "synthetic.rou.xml").unlink()
    _edit(synthetic_copy / "patrol.add.xml", 'vClass="authority"', 'vClass="bus"')
    with pytest.raises(ScenarioError) as err:
        load_scenario(synthetic_copy)
    assert "file missing" in str(err.value) and "must be 'authority'" in str(err.value)


def test_cli_reports_errors_without_traceback(synthetic_copy: Path) -> None:
    import subprocess
    import sys

    (synthetic_copy / "synthetic.net.xml").unlink()
    res = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "sim", "run", "--scenario", str(synthetic_copy),
         "--policy", "random", "--no-background", "--runs-dir", str(synthetic_copy / "runs")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 2
    assert "network file missing" in res.stderr
    assert "Traceback" not in res.stderr
