"""Scenarios from OpenStreetMap, for any city (recipe ``kind: osm`` and ``patrol nets build --osm``).

The recipe (:data:`NETCONVERT_OSM_OPTIONS`, see docs/networks.md):
passenger and authority roads only, junction clusters joined (dual
carriageways, circles), OSM signals kept and more guessed, ramps and
roundabouts guessed, geometry-only nodes removed, isolated edges removed;
then the largest strongly connected part is kept (:mod:`sumo_nets.prune`),
so the patrol can't be trapped. ``polyconvert`` adds buildings/POIs when the
extract has them; ``amenity=fuel`` becomes the patrol's fuel stations.

The second half of this module assembles the parts every real-city scenario
has (stations, start edges, zone polygons, demand, README, report) and is
shared with :mod:`sumo_nets.dc_gis`.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from patrol_io.sumo_home import binary, run_tool, sumo_home
from patrol_io.vehicle import PATROL_VCLASS
from sumo_nets import demand, prune
from sumo_nets.common import PatrolType, ScenarioSpec, Station, write_scenario
from sumo_nets.zone_polys import zone_polygons_xml

Bbox = tuple[float, float, float, float]  # west, south, east, north (lon/lat, WGS84)

# The documented netconvert recipe for OSM input (docs/networks.md explains each).
NETCONVERT_OSM_OPTIONS: tuple[str, ...] = (
    "--keep-edges.by-vclass", f"passenger,{PATROL_VCLASS}",
    "--remove-edges.isolated",
    "--junctions.join",
    "--tls.guess-signals",
    "--tls.discard-simple",
    "--tls.join",
    "--tls.guess",
    "--ramps.guess",
    "--roundabouts.guess",
    "--geometry.remove",
    "--output.street-names",
    "--output.original-names",
)  # fmt: skip

DEFAULT_DATE_WINDOW = (dt.date(2024, 1, 1), dt.date(2024, 12, 31))
ZONE_H3_RESOLUTION = 8
# A real fuel station farther than this from every drivable edge is left out.
MAX_STATION_SNAP_M = 300.0  # display hexagons (~0.74 km²), the forecaster's default zones


class OsmInputError(ValueError):
    """The OSM input can't be used: unreadable, not OSM, or no roads in the bbox."""


# --- reading and checking the OSM input --------------------------------------


@dataclass
class OsmSummary:
    """What the extract holds, from one pass of pyosmium (before netconvert)."""

    path: str
    nodes: int = 0
    ways: int = 0
    road_ways: int = 0  # highway=* ways a car may use
    road_ways_in_bbox: int = 0
    buildings: int = 0
    fuel: list[tuple[float, float, str]] = field(default_factory=list)  # lon, lat, name
    data_bbox: Bbox | None = None


# highway values netconvert's OSM typemap turns into car roads.
CAR_HIGHWAYS = frozenset(
    [
        "motorway",
        "motorway_link",
        "trunk",
        "trunk_link",
        "primary",
        "primary_link",
        "secondary",
        "secondary_link",
        "tertiary",
        "tertiary_link",
        "unclassified",
        "residential",
        "living_street",
        "service",
        "road",
    ]
)


def parse_bbox(text: str | Sequence[float] | None) -> Bbox | None:
    """``"W,S,E,N"`` (lon/lat) or a 4-sequence -> checked tuple; None stays None."""
    if text is None:
        return None
    try:
        parts = [float(v) for v in (text.split(",") if isinstance(text, str) else text)]
    except ValueError as exc:
        msg = f"bbox {text!r}: expected four numbers W,S,E,N in degrees (lon/lat)"
        raise OsmInputError(msg) from exc
    if len(parts) != 4:
        msg = f"bbox {text!r}: expected four numbers W,S,E,N, got {len(parts)}"
        raise OsmInputError(msg)
    w, s, e, n = parts
    problems = []
    if not (-180 <= w < e <= 180):
        problems.append(f"west {w} must be < east {e}, both in [-180, 180]")
    if not (-90 <= s < n <= 90):
        problems.append(f"south {s} must be < north {n}, both in [-90, 90]")
    if problems:
        msg = f"bbox {text!r}: " + "; ".join(problems) + " (order is W,S,E,N, lon/lat)"
        raise OsmInputError(msg)
    return (w, s, e, n)


def _inside(lon: float, lat: float, bbox: Bbox) -> bool:
    return bbox[0] <= lon <= bbox[2] and bbox[1] <= lat <= bbox[3]


def read_osm(osm_path: str | Path, *, bbox: Bbox | None, xml_out: Path) -> OsmSummary:
    """Check ``osm_path`` (.osm, .osm.gz, .osm.bz2, .pbf) and write it as OSM XML for netconvert.

    netconvert reads only OSM XML; pyosmium converts PBF. Raises
    :class:`OsmInputError` for an unreadable or non-OSM file and for a bbox
    with no roads.
    """
    import osmium

    path = Path(osm_path)
    if not path.is_file():
        msg = f"OSM file {path} does not exist: give an .osm, .osm.gz or .osm.pbf extract"
        raise OsmInputError(msg)
    summary = OsmSummary(path=str(path))
    lons: list[float] = []
    lats: list[float] = []
    xml_out.parent.mkdir(parents=True, exist_ok=True)
    if xml_out.exists():
        xml_out.unlink()
    try:
        writer = osmium.SimpleWriter(str(xml_out))
        try:
            fp = osmium.FileProcessor(str(path)).with_locations()
            for entity in fp:
                obj: Any = entity  # Node | Way | Relation | … (pyosmium's union)
                if obj.is_node():
                    summary.nodes += 1
                    if obj.location.valid():
                        lons.append(obj.location.lon)
                        lats.append(obj.location.lat)
                        if obj.tags.get("amenity") == "fuel":
                            summary.fuel.append(
                                (obj.location.lon, obj.location.lat, obj.tags.get("name", ""))
                            )
                elif obj.is_way():
                    summary.ways += 1
                    _count_way(obj, summary, bbox)
                writer.add(obj)
        finally:
            writer.close()
    except RuntimeError as exc:
        msg = (
            f"{path} is not a readable OpenStreetMap file ({exc}); give OSM XML (.osm, "
            ".osm.gz, .osm.bz2) or PBF (.osm.pbf), e.g. from `patrol nets download`"
        )
        raise OsmInputError(msg) from exc
    if lons:
        summary.data_bbox = (min(lons), min(lats), max(lons), max(lats))
    if summary.nodes == 0 or summary.road_ways == 0:
        msg = (
            f"{path}: no roads found ({summary.nodes} nodes, {summary.ways} ways, none tagged "
            "highway=* for cars); is it an OSM extract of a road network?"
        )
        raise OsmInputError(msg)
    if bbox is not None and summary.road_ways_in_bbox == 0:
        data = summary.data_bbox
        where = f"; the data covers {','.join(f'{v:.5f}' for v in data)}" if data else ""
        msg = (
            f"{path}: no roads inside bbox {','.join(f'{v:.5f}' for v in bbox)} (W,S,E,N)"
            f"{where}. Check the bbox order (W,S,E,N, lon/lat) and that it overlaps the extract"
        )
        raise OsmInputError(msg)
    return summary


def _count_way(way: Any, summary: OsmSummary, bbox: Bbox | None) -> None:
    tags = way.tags
    if "building" in tags:
        summary.buildings += 1
    locs = [n.location for n in way.nodes if n.location.valid()]
    if tags.get("amenity") == "fuel" and locs:
        lon = sum(loc.lon for loc in locs) / len(locs)
        lat = sum(loc.lat for loc in locs) / len(locs)
        summary.fuel.append((lon, lat, tags.get("name", "")))
    if tags.get("highway") in CAR_HIGHWAYS:
        summary.road_ways += 1
        if bbox is None or any(_inside(loc.lon, loc.lat, bbox) for loc in locs):
            summary.road_ways_in_bbox += 1


def netconvert_osm(
    osm_xml: Path, net_out: Path, *, bbox: Bbox | None, extra: Sequence[str] = ()
) -> None:
    args = [binary("netconvert"), "--osm-files", str(osm_xml), *NETCONVERT_OSM_OPTIONS]
    if bbox is not None:
        args += ["--keep-edges.in-geo-boundary", ",".join(f"{v:.7f}" for v in bbox)]
    args += [*extra, "--output-file", str(net_out), "--no-warnings"]
    run_tool(args, what=f"netconvert (OSM {osm_xml.name})")


def polyconvert_osm(osm_xml: Path, net_file: Path, poly_out: Path) -> None:
    """Buildings and POIs for display, with SUMO's own OSM polygon typemap."""
    typemap = sumo_home() / "data" / "typemap" / "osmPolyconvert.typ.xml"
    run_tool(
        [
            binary("polyconvert"),
            "--net-file", str(net_file),
            "--osm-files", str(osm_xml),
            "--type-file", str(typemap),
            "--output-file", str(poly_out),
            "--no-warnings",
        ],
        what=f"polyconvert (OSM {osm_xml.name})",
    )  # fmt: skip


# --- building a scenario -------------------------------------------------------


def build(recipe: dict[str, Any], *, out_dir: Path, data_dir: Path | None, seed: int) -> Path:
    """Build a scenario from an OSM recipe (``sumo_nets/<name>/recipe.yaml``); return scenario.yaml."""
    source = recipe.get("source") or {}
    rel = source.get("osm")
    if not rel:
        msg = f"recipe {recipe.get('name')}: source.osm (path under the data dir) is missing"
        raise OsmInputError(msg)
    osm_path = Path(rel)
    if not osm_path.is_absolute():
        if data_dir is None:
            msg = (
                f"recipe {recipe.get('name')} needs the shared data file {rel}: pass "
                "--data-dir or set PATROL_DATA_DIR"
            )
            raise FileNotFoundError(msg)
        osm_path = Path(data_dir) / rel
    return build_from_file(
        osm_path,
        name=recipe["name"],
        bbox=recipe.get("bbox"),
        out_dir=out_dir,
        data_dir=data_dir,
        seed=seed,
        recipe={"build_command": f"patrol nets build --scenario {recipe['name']}", **recipe},
    )


def build_from_file(
    osm_path: str | Path,
    *,
    name: str,
    bbox: str | Sequence[float] | None,
    out_dir: Path,
    data_dir: Path | None = None,
    seed: int = 0,
    recipe: dict[str, Any] | None = None,
) -> Path:
    """Ad-hoc build of any OSM extract into ``out_dir``; return the scenario.yaml path.

    ``recipe`` gives the optional settings of a shipped recipe (city,
    timezone, date window, traffic, stations); an ad-hoc build uses the
    defaults documented in docs/networks.md.
    """
    recipe = dict(recipe or {})
    box = parse_bbox(bbox)
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    net_file = out / f"{name}.net.xml"
    with tempfile.TemporaryDirectory(prefix="patrol-osm-") as tmp:
        osm_xml = Path(tmp) / "source.osm"
        summary = read_osm(osm_path, bbox=box, xml_out=osm_xml)
        netconvert_osm(osm_xml, net_file, bbox=box, extra=recipe.get("netconvert_extra", ()))
        scc = prune.prune_to_largest_scc(
            net_file,
            vclass=PATROL_VCLASS,
            min_share=float(recipe.get("min_scc_share", prune.MIN_SCC_SHARE)),
            what=f"scenario {name}",
        )
        extra_add: list[str] = []
        if summary.buildings:
            poly = out / "buildings.poly.xml"
            polyconvert_osm(osm_xml, net_file, poly)
            extra_add.append(poly.name)
    rel_source = _relative_source(Path(osm_path), data_dir)
    sources = [
        {
            "file": rel_source,
            "what": "OpenStreetMap extract",
            "licence": "© OpenStreetMap contributors, ODbL 1.0 (opendatacommons.org/licenses/odbl)",
        }
    ]
    build_cmd = recipe.get(
        "build_command",
        f"patrol nets build-osm --osm {rel_source} --name {name}"
        + (f" --bbox {','.join(str(v) for v in box)}" if box else ""),
    )
    return assemble_scenario(
        out,
        name=name,
        net_file=net_file,
        recipe=recipe,
        seed=seed,
        scc=scc,
        fuel_points=summary.fuel,
        extra_additional=extra_add,
        sources=sources,
        build_notes=[
            f"OSM read with pyosmium: {summary.nodes} nodes, {summary.ways} ways, "
            f"{summary.road_ways} car roads, {summary.buildings} buildings, "
            f"{len(summary.fuel)} amenity=fuel.",
            "netconvert "
            + " ".join(NETCONVERT_OSM_OPTIONS)
            + (f" --keep-edges.in-geo-boundary {','.join(str(v) for v in box)}" if box else ""),
        ],
        build_command=build_cmd,
    )


def _relative_source(path: Path, data_dir: Path | None) -> str:
    if data_dir is not None:
        try:
            return str(path.resolve().relative_to(Path(data_dir).resolve()))
        except ValueError:
            pass
    return path.name


# --- scenario parts shared by the real-city builders --------------------------


def _edge_lines(net: Any, edges: Sequence[Any]) -> list[Any]:
    from shapely.geometry import LineString

    return [LineString(e.getShape()) for e in edges]


def eligible_edges(
    net: Any, keep: set[str] | None = None, *, min_length: float = 30.0
) -> list[Any]:
    """Edges a station or a shift start may sit on: the patrol may drive them, not motorways."""
    out = []
    for e in net.getEdges():
        if e.getFunction() == "internal" or not e.allows(PATROL_VCLASS):
            continue
        if keep is not None and e.getID() not in keep:
            continue
        if e.getLength() < min_length or "motorway" in (e.getType() or ""):
            continue
        if e.getSpeed() > 20.0:  # > 72 km/h: no kerbside station there
            continue
        out.append(e)
    return sorted(out, key=lambda e: e.getID())


def _grid_targets(bounds: tuple[float, float, float, float], n: int) -> list[tuple[float, float]]:
    """Centres of an (about square) grid of n cells over the bounds, row by row."""
    xmin, ymin, xmax, ymax = bounds
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    pts = []
    for i in range(n):
        r, c = divmod(i, cols)
        pts.append(
            (xmin + (c + 0.5) * (xmax - xmin) / cols, ymin + (r + 0.5) * (ymax - ymin) / rows)
        )
    return pts


def _nearest_edges(
    edges: Sequence[Any], lines: Sequence[Any], points: Sequence[tuple[float, float]]
) -> list[tuple[Any, float]]:
    """For each point the nearest edge (distinct where possible) and the offset along it."""
    from shapely import STRtree
    from shapely.geometry import Point

    tree = STRtree(lines)
    used: set[str] = set()
    out = []
    for x, y in points:
        p = Point(x, y)
        idx = tree.query_nearest(p, all_matches=False)
        order = [int(i) for i in idx]
        # Prefer an edge not used yet: look at the few nearest.
        cand = sorted(range(len(lines)), key=lambda i: lines[i].distance(p))[:20] if used else order
        pick = next((i for i in cand if edges[i].getID() not in used), order[0])
        used.add(edges[pick].getID())
        out.append((edges[pick], float(lines[pick].project(p))))
    return out


def _station_on(edge: Any, offset: float, *, sid: str, name: str) -> Station:
    lane = next(ln for ln in edge.getLanes() if ln.allows(PATROL_VCLASS))
    length = lane.getLength()
    size = min(20.0, max(5.0, length - 10.0))
    start = min(max(offset - size / 2, 2.0), max(0.0, length - size - 2.0))
    return Station(id=sid, lane=lane.getID(), start_pos=start, end_pos=start + size, name=name)


def place_stations(
    net: Any,
    keep: set[str],
    *,
    fuel_points: Sequence[tuple[float, float, str]],
    count: int,
) -> tuple[list[Station], str]:
    """Fuel stations: real ``amenity=fuel`` where given, else the grid rule; and which was used.

    Rule without real stations (docs/networks.md): split the network's
    bounding box into ``count`` cells of a near-square grid and put a station
    on the eligible edge nearest each cell centre.
    """
    edges = eligible_edges(net, keep)
    if not edges:
        msg = "no edge can carry a station (all shorter than 30 m, motorways or not in the SCC)"
        raise prune.NetworkConnectivityError(msg)
    lines = _edge_lines(net, edges)
    xmin, ymin, xmax, ymax = net.getBoundary()
    from shapely import STRtree
    from shapely.geometry import Point

    tree = STRtree(lines)
    inside = []
    for lon, lat, name in fuel_points:
        x, y = net.convertLonLat2XY(lon, lat)
        near = tree.query_nearest(Point(x, y), max_distance=MAX_STATION_SNAP_M)
        if len(near):
            inside.append((x, y, name))
    if inside:
        picks = _nearest_edges(edges, lines, [(x, y) for x, y, _ in inside])
        stations = [
            _station_on(e, off, sid=f"fuel_{i}", name=inside[i][2] or "OSM amenity=fuel")
            for i, (e, off) in enumerate(picks)
        ]
        return stations, f"{len(stations)} real OSM amenity=fuel stations"
    picks = _nearest_edges(edges, lines, _grid_targets((xmin, ymin, xmax, ymax), count))
    stations = [
        _station_on(e, off, sid=f"fuel_{i}", name=f"placed (grid cell {i})")
        for i, (e, off) in enumerate(picks)
    ]
    return stations, f"{len(stations)} stations placed by the grid rule (no OSM amenity=fuel)"


def pick_start_edges(net: Any, keep: set[str], *, count: int = 8) -> list[str]:
    """Shift starts spread over the network: eligible edges nearest a grid's cell centres."""
    edges = eligible_edges(net, keep)
    picks = _nearest_edges(edges, _edge_lines(net, edges), _grid_targets(net.getBoundary(), count))
    return sorted({e.getID() for e, _ in picks})


def zones_poly_xml(net: Any, *, resolution: int = ZONE_H3_RESOLUTION) -> str:
    """H3 hexagons over the network's bounding box as SUMO polygons (outlines, for sumo-gui)."""
    import h3

    xmin, ymin, xmax, ymax = net.getBoundary()
    corners = [
        net.convertXY2LonLat(x, y)
        for x, y in [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
    ]
    poly = h3.LatLngPoly([(lat, lon) for lon, lat in corners])
    # Every hexagon that touches the box, not only those whose centre lies in it.
    cells = h3.h3shape_to_cells_experimental(poly, resolution, contain="overlap")
    note = f"H3 zones (resolution {resolution}) over the network"
    return zone_polygons_xml(net, cells, note=note)[0]


def _date(value: Any) -> dt.date:
    return value if isinstance(value, dt.date) else dt.date.fromisoformat(str(value))


def assemble_scenario(
    out: Path,
    *,
    name: str,
    net_file: Path,
    recipe: dict[str, Any],
    seed: int,
    scc: prune.SccReport,
    fuel_points: Sequence[tuple[float, float, str]],
    extra_additional: Sequence[str],
    sources: Sequence[dict[str, str]],
    build_notes: Sequence[str],
    build_command: str,
    counts: Sequence[demand.EdgeCount] | None = None,
    net_report_extra: dict[str, Any] | None = None,
) -> Path:
    """Demand, stations, start edges, zones, README and report; then write_scenario."""
    import sumolib

    from sumo_nets import netreport

    net = sumolib.net.readNet(str(net_file), withInternal=False)
    keep = {e.getID() for e in net.getEdges()}
    st_cfg = recipe.get("stations") or {}
    stations, station_rule = place_stations(
        net, keep, fuel_points=fuel_points, count=int(st_cfg.get("count", 2))
    )
    start_edges = pick_start_edges(net, keep, count=int(recipe.get("start_edges", 8)))
    (out / "zones.poly.xml").write_text(zones_poly_xml(net))

    traffic = dict(recipe.get("traffic") or {"mode": "random", "peak_density": 6.0})
    routes = out / f"{name}.rou.xml"
    fit: dict[str, Any] | None = None
    if traffic.get("mode") == "counts":
        if not counts:
            msg = f"scenario {name}: traffic.mode is counts but no counted edge matched the net"
            raise ValueError(msg)
        fit = demand.calibrated_trips(
            net_file,
            routes,
            counts=counts,
            seed=seed,
            scale=float(traffic.get("scale", 1.0)),
            candidates=int(traffic.get("candidates", 4000)),
            counts_file=out / "counts.edgedata.xml",
        )
        (out / "count_fit.json").write_text(json.dumps(fit, indent=1) + "\n")
        traffic_line = (
            f"routes fitted (weighted NNLS) to {fit['counted_edges']} counted edges "
            f"(scale {traffic.get('scale', 1.0)}): {fit['vehicles']} vehicles, "
            f"GEH<5 in {fit['geh_lt5_share']:.0%} of counted edge-hours"
        )
    else:
        n = demand.random_trips(
            net_file,
            routes,
            peak_density=float(traffic.get("peak_density", 6.0)),
            max_distance_m=traffic.get("max_trip_m"),
            routed=bool(traffic.get("routed", True)),
            seed=seed,
        )
        traffic_line = (
            f"randomTrips at {traffic.get('peak_density', 6.0)} vehicles/h per lane-km in the "
            f"peak hour, hourly profile of sumo_nets.demand: {n} vehicles"
            + ("" if traffic.get("routed", True) else " (trips, routed by SUMO at departure)")
        )

    window = recipe.get("date_window") or {}
    date_window = (
        _date(window.get("start", DEFAULT_DATE_WINDOW[0])),
        _date(window.get("end", DEFAULT_DATE_WINDOW[1])),
    )
    report = netreport.network_report(net_file, routes=routes)
    report["scc_before_pruning"] = scc.as_dict()
    report["stations"] = station_rule
    report["traffic"] = traffic_line
    if fit is not None:
        report["count_fit"] = {k: v for k, v in fit.items() if k != "per_edge"}
    if net_report_extra:
        report.update(net_report_extra)
    (out / "network_report.json").write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")

    patrol_cfg = recipe.get("patrol") or {}
    spec = ScenarioSpec(
        name=name,
        city=str(recipe.get("city", name)),
        timezone=str(recipe.get("timezone", "UTC")),
        net_file=net_file.name,
        route_files=[routes.name],
        start_edges=start_edges,
        stations=stations,
        date_window=date_window,
        patrol=PatrolType(**patrol_cfg),
        extra_additional=["zones.poly.xml", *extra_additional],
        extra={"build": {"seed": seed, "traffic": traffic_line, "stations": station_rule}},
        readme=_readme(
            name=name,
            sources=sources,
            notes=[*build_notes, _scc_line(scc), traffic_line, station_rule],
            report=report,
            build_command=build_command,
        ),
    )
    return write_scenario(out, spec)


def _scc_line(scc: prune.SccReport) -> str:
    return (
        f"Largest strongly connected part kept: {scc.edges_in_largest_scc} of {scc.edges_before} "
        f"edges ({scc.share:.1%}); pruning removed {len(scc.removed_edges)} edges, "
        f"{scc.km_before - scc.km_kept:.2f} km."
    )


def _readme(
    *,
    name: str,
    sources: Sequence[dict[str, str]],
    notes: Sequence[str],
    report: dict[str, Any],
    build_command: str,
) -> str:
    lines = [f"# Scenario `{name}`", "", "Built by the patrol testbed; open with", ""]
    lines += [f"    sumo-gui -c {name}.sumocfg", "", "## Sources and licences", ""]
    for s in sources:
        lines.append(f"- `{s['file']}` — {s['what']}. Licence: {s['licence']}.")
    lines += ["", "## How it was built", "", f"    {build_command}", ""]
    lines += [f"- {n}" for n in notes]
    lines += ["", "## Network", ""]
    for key in ("junctions", "edges", "km_edges", "km_lanes", "one_way_share", "vehicles"):
        if key in report:
            lines.append(f"- {key}: {report[key]}")
    lines += [
        "",
        "Risk tables (`risk/`) are written later by `patrol data` / `patrol forecast`.",
        "",
    ]
    return "\n".join(lines)
