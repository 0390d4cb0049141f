"""The parts every real-city scenario has, around a built and pruned net (OSM and DC GIS builders).

Fuel stations (real ones snapped to drivable edges, else spread over the
net), shift start edges, the H3 zone polygons sumo-gui shows, background
demand (random trips or routes fitted to traffic counts), the network report
and the README; then :func:`sumo_nets.common.write_scenario`.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from patrol_io.vehicle import PATROL_VCLASS
from sumo_nets import demand, prune
from sumo_nets.common import (
    DEFAULT_SIM,
    ROUTING_OPTIONS,
    PatrolType,
    ScenarioSpec,
    Station,
    write_scenario,
)
from sumo_nets.zone_polys import zone_polygons_xml

DEFAULT_DATE_WINDOW = (dt.date(2024, 1, 1), dt.date(2024, 12, 31))
ZONE_H3_RESOLUTION = 8
# A real fuel station farther than this from every drivable edge is left out.
MAX_STATION_SNAP_M = 300.0  # display hexagons (~0.74 km²), the forecaster's default zones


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

    sim = _sim_options(traffic)
    if "rerouting_period_s" in sim:
        traffic_line += (
            f"; background vehicles reroute on current travel times every "
            f"{sim['rerouting_period_s']:g} s (SUMO's rerouting device; the patrol has none)"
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
        timezone=_timezone(recipe, name),
        net_file=net_file.name,
        route_files=[routes.name],
        start_edges=start_edges,
        stations=stations,
        date_window=date_window,
        patrol=PatrolType(**patrol_cfg),
        extra_additional=["zones.poly.xml", *extra_additional],
        sim=sim,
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


def _timezone(recipe: dict[str, Any], name: str) -> str:
    """The recipe's time zone; none is an error, never UTC by default (shifts are local)."""
    if not recipe.get("timezone"):
        msg = (
            f"scenario {name}: no time zone: give the recipe a `timezone:` (an IANA name), or "
            "build with `patrol nets build-osm --tz ZONE | --city dc|seattle`"
        )
        raise ValueError(msg)
    return str(recipe["timezone"])


def _sim_options(traffic: dict[str, Any]) -> dict[str, Any]:
    """SUMO options of the scenario's .sumocfg; ``traffic.rerouting_period_s`` makes the
    background traffic reroute on current travel times every that many seconds, and
    ``traffic.routing`` sets SUMO's routing options (``ROUTING_OPTIONS``)."""
    sim = dict(DEFAULT_SIM)
    if traffic.get("rerouting_period_s"):
        sim["rerouting_period_s"] = float(traffic["rerouting_period_s"])
    routing = dict(traffic.get("routing") or {})
    unknown = sorted(set(routing) - ROUTING_OPTIONS)
    if unknown:
        msg = f"traffic.routing: unknown SUMO routing options {unknown}; known: {sorted(ROUTING_OPTIONS)}"
        raise ValueError(msg)
    if routing:
        sim["routing"] = {k: str(v) for k, v in routing.items()}
    return sim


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
