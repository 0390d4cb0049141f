"""Network report and map of a built scenario: size, one-way share, connectivity, traffic.

``network_report`` counts what a reader of a paper wants to know about a
network (junctions, edges, km of road, share of one-way streets, strong
connectivity); ``traffic_per_edge`` counts background vehicles per edge
from the routes; ``plot_network`` draws the network with that traffic.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path
from typing import Any

from patrol_io.vehicle import PATROL_VCLASS
from sumo_nets import prune


def _net(net_file: str | Path) -> Any:
    import sumolib

    return sumolib.net.readNet(str(net_file), withInternal=False)


def traffic_per_edge(
    routes: str | Path, *, begin_s: float = 0.0, end_s: float = 86400.0
) -> Counter[str]:
    """Vehicles whose route uses each edge, for departures in [begin_s, end_s)."""
    from sumo_nets.demand import iter_vehicle_routes

    counts: Counter[str] = Counter()
    for depart, edges in iter_vehicle_routes(routes):
        if begin_s <= depart < end_s:
            counts.update(edges)
    return counts


def network_report(net_file: str | Path, *, routes: str | Path | None = None) -> dict[str, Any]:
    """Junctions, edges, km, one-way share, connectivity (and vehicles) of a SUMO net."""
    net = _net(net_file)
    edges = [e for e in net.getEdges() if e.getFunction() != "internal"]
    junctions = [n for n in net.getNodes() if n.getType() != "internal"]
    pairs = {(e.getFromNode().getID(), e.getToNode().getID()) for e in edges}
    one_way = sum(1 for e in edges if (e.getToNode().getID(), e.getFromNode().getID()) not in pairs)
    km_edges = sum(e.getLength() for e in edges) / 1000.0
    km_lanes = sum(e.getLength() * e.getLaneNumber() for e in edges) / 1000.0
    # Centreline km: a two-way street counts once.
    seen: set[frozenset[str]] = set()
    km_centre = 0.0
    for e in sorted(edges, key=lambda e: e.getID()):
        key = frozenset((e.getFromNode().getID(), e.getToNode().getID()))
        if key in seen and len(key) == 2:
            continue
        seen.add(key)
        km_centre += e.getLength() / 1000.0
    _, scc = prune.largest_scc(net_file, vclass=PATROL_VCLASS)
    types = Counter((e.getType() or "none") for e in edges)
    xmin, ymin, xmax, ymax = net.getBoundary()
    report: dict[str, Any] = {
        "net": Path(net_file).name,
        "junctions": len(junctions),
        "traffic_lights": sum(1 for n in junctions if n.getType() == "traffic_light"),
        "edges": len(edges),
        "lanes": sum(e.getLaneNumber() for e in edges),
        "km_edges": round(km_edges, 2),
        "km_lanes": round(km_lanes, 2),
        "km_centreline": round(km_centre, 2),
        "one_way_share": round(one_way / len(edges), 4) if edges else 0.0,
        "largest_scc_share": round(scc.share, 4),
        "scc_components": scc.components,
        "extent_km": [round((xmax - xmin) / 1000, 2), round((ymax - ymin) / 1000, 2)],
        "edge_types": dict(sorted(types.items())),
        "zero_length_edges": sum(1 for e in edges if e.getLength() < 0.1),
        # Shorter than a car: the patrol can drive through but not be inserted on one.
        "edges_shorter_than_5m": sum(1 for e in edges if e.getLength() < 5.0),
    }
    if routes is not None and Path(routes).exists():
        n = sum(1 for _, el in ET.iterparse(routes) if el.tag in ("vehicle", "trip"))
        report["vehicles"] = n
    return report


def plot_network(
    net_file: str | Path,
    png: str | Path,
    *,
    routes: str | Path | None = None,
    stations: list[tuple[float, float]] | None = None,
    title: str = "",
) -> Path:
    """PNG of the network, edges coloured and widened by background vehicles per day."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    net = _net(net_file)
    edges = [e for e in net.getEdges() if e.getFunction() != "internal"]
    traffic = (
        traffic_per_edge(routes) if routes is not None and Path(routes).exists() else Counter()
    )
    segs = [e.getShape() for e in edges]
    vals = [traffic.get(e.getID(), 0) for e in edges]
    vmax = max(vals) if vals and max(vals) > 0 else 1
    fig, ax = plt.subplots(figsize=(9, 9), dpi=110)
    widths = [0.4 + 2.6 * (v / vmax) for v in vals]
    lc = LineCollection(segs, array=vals, cmap="plasma", linewidths=widths)
    lc.set_clim(0, vmax)
    ax.add_collection(lc)
    if stations:
        xs, ys = zip(*stations, strict=True)
        ax.scatter(xs, ys, marker="^", s=80, c="limegreen", edgecolors="k", zorder=5, label="fuel")
        ax.legend(loc="upper right")
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or Path(net_file).name)
    cb = fig.colorbar(lc, ax=ax, shrink=0.7)
    cb.set_label("background vehicles per day (routes)")
    fig.tight_layout()
    png = Path(png)
    fig.savefig(png)
    plt.close(fig)
    return png


def station_points(additional: str | Path, net_file: str | Path) -> list[tuple[float, float]]:
    """x, y of the fuel stations (parkingAreas tagged patrol.station=fuel) of a scenario."""
    net = _net(net_file)
    pts = []
    for _, el in ET.iterparse(additional):
        if el.tag != "parkingArea":
            continue
        lane = net.getLane(el.get("lane", ""))
        pos = (float(el.get("startPos", "0")) + float(el.get("endPos", "0"))) / 2
        import sumolib

        pts.append(sumolib.geomhelper.positionAtShapeOffset(lane.getShape(), pos))
    return pts


def summary_line(name: str, report: dict[str, Any]) -> str:
    """One line for logs and the report: size, connectivity and count fit."""
    line = (
        f"{name}: {report['junctions']} junctions, {report['edges']} edges, "
        f"{report['km_centreline']} km of road ({report['km_lanes']} lane-km), "
        f"one-way {report['one_way_share']:.0%}, largest SCC {report['largest_scc_share']:.1%}"
    )
    if "vehicles" in report:
        line += f", {report['vehicles']} background vehicles"
    fit = report.get("count_fit")
    if fit:
        line += (
            f"; counts: GEH<5 in {fit['geh_lt5_share']:.0%} of {fit['edge_hours']} "
            f"counted edge-hours (median GEH {fit['geh_median']})"
        )
    return line


def report_scenario(folder: str | Path, out_dir: str | Path) -> tuple[dict[str, Any], Path]:
    """The report of a built scenario (with what its build recorded) and its PNG, in ``out_dir``.

    Returns the report and the PNG's path; ``network_report.json`` is written beside it.
    """
    from patrol_io.scenario_file import read_scenario_file

    folder, out = Path(folder), Path(out_dir)
    doc = read_scenario_file(folder)
    name = str(doc["name"])
    net = folder / doc["net"]
    routes = folder / doc["routes"][0]
    out.mkdir(parents=True, exist_ok=True)
    report = network_report(net, routes=routes)
    built = folder / "network_report.json"
    if built.exists():
        prior = json.loads(built.read_text())
        for key in ("scc_before_pruning", "source_fixes", "count_fit", "aadt", "stations"):
            if key in prior:
                report[key] = prior[key]
    report["build"] = doc.get("build", {})
    (out / "network_report.json").write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
    stations = station_points(folder / "patrol.add.xml", net)
    fit = report.get("count_fit")
    extra = f", GEH<5 {fit['geh_lt5_share']:.0%} of counted edge-hours" if fit else ""
    title = (
        f"{name}: {report['junctions']} junctions, {report['edges']} edges, "
        f"{report['km_centreline']} km{extra}"
    )
    png = plot_network(net, out / f"{name}.png", routes=routes, stations=stations, title=title)
    return report, png
