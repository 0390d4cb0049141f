"""Bad inputs to the network builders give clear messages, never a SUMO traceback alone."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from testkit import need

TRIANGLE = "seattle/network/osm/seattle_osm_seattle_triangle.osm"
DOWNTOWN_GZ = "seattle/network/osm/seattle_osm_downtown_telenav_2020_clean.osm.gz"


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"\x00\x01\x02 not osm at all", "not a readable OpenStreetMap file"),
        (b"<html><body>404</body></html>", "not a readable OpenStreetMap file"),
        (
            b'<?xml version="1.0"?><osm version="0.6"><node id="1" lat="47.6" lon="-122.3"/></osm>',
            "no roads found",
        ),
    ],
)
def test_unreadable_or_roadless_osm(tmp_path: Path, content: bytes, words: str) -> None:
    from sumo_nets import osm

    bad = tmp_path / "bad.osm"
    bad.write_bytes(content)
    with pytest.raises(osm.OsmInputError, match=words) as exc:
        osm.read_osm(bad, bbox=None, xml_out=tmp_path / "x.osm")
    assert str(bad) in str(exc.value)


def test_missing_file_and_bad_bbox(tmp_path: Path) -> None:
    from sumo_nets import osm

    with pytest.raises(osm.OsmInputError, match="does not exist"):
        osm.read_osm(tmp_path / "nope.osm.pbf", bbox=None, xml_out=tmp_path / "x.osm")
    with pytest.raises(osm.OsmInputError, match="south 47.7 must be < north 47.6"):
        osm.parse_bbox("-122.4,47.7,-122.3,47.6")
    with pytest.raises(osm.OsmInputError, match="four numbers"):
        osm.parse_bbox("-122.4,47.7")


@pytest.mark.realdata
def test_bbox_with_no_roads(tmp_path: Path, data: Path) -> None:
    from sumo_nets import osm

    src = need(data, DOWNTOWN_GZ)
    with pytest.raises(osm.OsmInputError, match=r"no roads inside bbox .* the data covers"):
        osm.build_from_file(
            src, name="sound", bbox=(-122.45, 47.60, -122.44, 47.61), out_dir=tmp_path / "s"
        )  # Elliott Bay: water


def _rings_net(tmp_path: Path, n_rings: int) -> Path:
    """Disjoint two-way rings of four nodes; no U-turns at their corners, so each
    direction of each ring is its own strongly connected part of four edges."""
    from patrol_io.sumo_home import binary, run_tool

    nodes, edges = [], []
    for r in range(n_rings):
        ox = r * 1000
        pts = [(ox, 0), (ox + 200, 0), (ox + 200, 200), (ox, 200)]
        for i, (x, y) in enumerate(pts):
            nodes.append(f'<node id="r{r}n{i}" x="{x}" y="{y}"/>')
        for i in range(4):
            a, b = f"r{r}n{i}", f"r{r}n{(i + 1) % 4}"
            edges.append(f'<edge id="r{r}e{i}" from="{a}" to="{b}" numLanes="1" speed="13.9"/>')
            edges.append(f'<edge id="-r{r}e{i}" from="{b}" to="{a}" numLanes="1" speed="13.9"/>')
    (tmp_path / "r.nod.xml").write_text("<nodes>" + "".join(nodes) + "</nodes>")
    (tmp_path / "r.edg.xml").write_text("<edges>" + "".join(edges) + "</edges>")
    net = tmp_path / "rings.net.xml"
    run_tool(
        [binary("netconvert"), "-n", str(tmp_path / "r.nod.xml"), "-e", str(tmp_path / "r.edg.xml"),
         "-o", str(net)],
        what="netconvert",
    )  # fmt: skip
    return net


def test_network_falling_apart_is_refused(tmp_path: Path) -> None:
    from sumo_nets import prune

    net = _rings_net(tmp_path, 3)
    with pytest.raises(prune.NetworkConnectivityError, match=r"holds only 4 of 24 edges \(17%"):
        prune.prune_to_largest_scc(net, what="rings")
    # Allowed to prune when the recipe accepts it: one ring is left.
    report = prune.prune_to_largest_scc(net, min_share=0.1, what="rings")
    assert report.share == pytest.approx(1 / 6) and len(report.removed_edges) == 20
    _, after = prune.largest_scc(net)
    assert after.edges_before == 4 and after.share == 1.0


@pytest.fixture(scope="module")
def triangle(tmp_path_factory: pytest.TempPathFactory, data: Path) -> Path:
    from sumo_nets import osm

    src = need(data, TRIANGLE)
    out = tmp_path_factory.mktemp("tri") / "tri"
    osm.build_from_file(
        src, name="tri", bbox=None, out_dir=out, seed=0,
        recipe={"traffic": {"mode": "random", "peak_density": 2.0}, "min_scc_share": 0.3},
    )  # fmt: skip
    return out


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("pattern", "words"),
    [
        (r"<vType .*?</vType>", "patrol vehicle type 'patrol_av' not found"),
        (r"<parkingArea .*?</parkingArea>", "no fuel station"),
    ],
)
def test_scenario_without_patrol_type_or_stations(
    triangle: Path, tmp_path: Path, pattern: str, words: str
) -> None:
    from patrol_sim.scenario import ScenarioError, load_scenario

    folder = tmp_path / "tri"
    shutil.copytree(triangle, folder)
    add = folder / "patrol.add.xml"
    add.write_text(re.sub(pattern, "", add.read_text(), flags=re.DOTALL))
    with pytest.raises(ScenarioError, match=words):
        load_scenario(folder)


@pytest.mark.realdata
def test_dc_bbox_without_blocks(tmp_path: Path, data: Path) -> None:
    from sumo_nets import dc_gis

    need(data, dc_gis.BLOCKS_FILE)
    recipe = {"name": "dc-nowhere", "bbox": [-77.30, 38.70, -77.29, 38.71]}
    with pytest.raises(dc_gis.DcGisError, match="no street blocks inside bbox"):
        dc_gis.build(recipe, out_dir=tmp_path / "x", data_dir=data, seed=0)


def test_dc_without_data_dir(tmp_path: Path) -> None:
    from sumo_nets import dc_gis

    with pytest.raises(FileNotFoundError, match="--data-dir"):
        dc_gis.build({"name": "dc-downtown"}, out_dir=tmp_path / "x", data_dir=None, seed=0)


def test_cli_reports_bad_osm_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.osm.pbf"
    bad.write_bytes(b"garbage")
    res = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "nets", "build-osm", "--osm", str(bad),
         "--name", "bad", "--build-dir", str(tmp_path / "b")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 2
    assert "not a readable OpenStreetMap file" in res.stderr
    assert "Traceback" not in res.stderr
