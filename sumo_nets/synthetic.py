"""The synthetic city: the embedded default that needs no data.

A grid of arterials (two lanes each way, signals where two meet), collectors
and one-way local streets, plus one diagonal avenue, written as plain SUMO XML
in lon/lat and turned into a georeferenced net by netconvert. Background
traffic comes from randomTrips + duarouter with a fixed seed and an hourly
profile; risk tables come from planted hotspots (synthetic_risk.py) until the
forecasting stage replaces them.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import Transformer

from patrol_io.sumo_home import binary, run_tool, tool
from patrol_io.vehicle import PATROL_VCLASS, PATROL_VTYPE
from sumo_nets.common import DEMAND_END_S, PatrolType, ScenarioSpec, Station, write_scenario
from sumo_nets.synthetic_risk import write_planted_risk
from sumo_nets.zone_polys import refresh_zone_polygons

# Relative background demand by hour of day (0-23): morning and evening peaks.
HOURLY_DEMAND = [
    0.15, 0.10, 0.08, 0.08, 0.12, 0.25, 0.55, 0.90, 1.00, 0.80, 0.65, 0.65,
    0.70, 0.70, 0.70, 0.80, 0.95, 1.00, 0.85, 0.65, 0.50, 0.40, 0.30, 0.20,
]  # fmt: skip


def utm_epsg(lat: float, lon: float) -> int:
    zone = int((lon + 180) // 6) + 1
    return (32600 if lat >= 0 else 32700) + zone


def _street_kind(index: int, *, arterial_every: int, n: int) -> str:
    if index % arterial_every == 0 or index == n - 1:
        return "arterial"
    if index % arterial_every == arterial_every // 2 + 1:
        return "collector"
    return "local"


def _oneway_direction(index: int, kind: str) -> int:
    """0 two-way, +1 one-way in increasing index, -1 decreasing (local streets alternate)."""
    if kind != "local" or index % 2 == 0:
        return 0
    return 1 if (index // 2) % 2 == 0 else -1


def write_plain_xml(recipe: dict[str, Any], out_dir: Path, seed: int) -> tuple[Path, Path, Path]:
    """Nodes (lon/lat), edges and edge types of the synthetic city as plain XML."""
    grid = recipe["grid"]
    n, s, every = int(grid["n"]), float(grid["spacing_m"]), int(grid["arterial_every"])
    rng = np.random.default_rng(seed)
    lat0, lon0 = float(recipe["center_lat"]), float(recipe["center_lon"])
    to_geo = Transformer.from_crs(utm_epsg(lat0, lon0), 4326, always_xy=True)
    to_utm = Transformer.from_crs(4326, utm_epsg(lat0, lon0), always_xy=True)
    cx, cy = to_utm.transform(lon0, lat0)
    half = (n - 1) * s / 2
    jitter = float(grid.get("jitter_m", 0.0))

    node_lines = ["<nodes>"]
    for i in range(n):
        for j in range(n):
            jx, jy = rng.uniform(-jitter, jitter, 2) if 0 < i < n - 1 and 0 < j < n - 1 else (0, 0)
            x, y = cx - half + i * s + jx, cy - half + j * s + jy
            lon, lat = to_geo.transform(x, y)
            ki = _street_kind(i, arterial_every=every, n=n)
            kj = _street_kind(j, arterial_every=every, n=n)
            ntype = "traffic_light" if ki == kj == "arterial" else "priority"
            node_lines.append(
                f'    <node id="n{i}_{j}" x="{lon:.7f}" y="{lat:.7f}" type="{ntype}"/>'
            )
    node_lines.append("</nodes>")

    speeds = recipe["speeds_kmh"]
    type_lines = ["<types>"]
    lanes = {"arterial": 2, "collector": 1, "local": 1}
    prio = {"arterial": 3, "collector": 2, "local": 1}
    for kind in ("arterial", "collector", "local"):
        type_lines.append(
            f'    <type id="{kind}" numLanes="{lanes[kind]}" speed="{speeds[kind] / 3.6:.2f}"'
            f' priority="{prio[kind]}"/>'
        )
    type_lines.append(
        f'    <type id="diagonal" numLanes="1" speed="{speeds["collector"] / 3.6:.2f}" priority="2"/>'
    )
    type_lines.append("</types>")

    edge_lines = ["<edges>"]

    def add(a: str, b: str, kind: str, name: str) -> None:
        edge_lines.append(
            f'    <edge id="{a}-{b}" from="{a}" to="{b}" type="{kind}" name="{name}"/>'
        )

    for j in range(n):  # horizontal streets (row j), west-east
        kind = _street_kind(j, arterial_every=every, n=n)
        d = _oneway_direction(j, kind)
        for i in range(n - 1):
            a, b = f"n{i}_{j}", f"n{i + 1}_{j}"
            if d >= 0:
                add(a, b, kind, f"{j + 1} Street")
            if d <= 0:
                add(b, a, kind, f"{j + 1} Street")
    for i in range(n):  # vertical avenues (column i), south-north
        kind = _street_kind(i, arterial_every=every, n=n)
        d = _oneway_direction(i, kind)
        for j in range(n - 1):
            a, b = f"n{i}_{j}", f"n{i}_{j + 1}"
            if d >= 0:
                add(a, b, kind, f"{chr(65 + i)} Avenue")
            if d <= 0:
                add(b, a, kind, f"{chr(65 + i)} Avenue")
    if grid.get("diagonal", False):
        for k in range(n - 1):
            a, b = f"n{k}_{k}", f"n{k + 1}_{k + 1}"
            add(a, b, "diagonal", "Diagonal Avenue")
            add(b, a, "diagonal", "Diagonal Avenue")
    edge_lines.append("</edges>")

    paths = (out_dir / "plain.nod.xml", out_dir / "plain.edg.xml", out_dir / "plain.typ.xml")
    for path, lines in zip(paths, (node_lines, edge_lines, type_lines), strict=True):
        path.write_text("\n".join(lines) + "\n")
    return paths


def build_net(recipe: dict[str, Any], out_dir: Path, seed: int) -> Path:
    nod, edg, typ = write_plain_xml(recipe, out_dir, seed)
    net = out_dir / f"{recipe['name']}.net.xml"
    run_tool(
        [
            binary("netconvert"),
            "--node-files", str(nod),
            "--edge-files", str(edg),
            "--type-files", str(typ),
            "--proj.plain-geo", "true",
            "--proj.utm", "true",
            "--no-turnarounds.except-deadend", "true",
            "--junctions.corner-detail", "5",
            "--tls.default-type", "static",
            "--output.street-names", "true",
            "--no-warnings", "true",
            "--output-file", str(net),
        ],
        what="netconvert (synthetic city)",
    )  # fmt: skip
    for p in (nod, edg, typ):
        p.unlink()
    return net


def build_demand(recipe: dict[str, Any], net: Path, out_dir: Path, seed: int) -> Path:
    """randomTrips + duarouter, the hourly profile over 32 h (day + next morning)."""
    demand = recipe["demand"]
    peak = float(demand["peak_veh_per_hour"])
    hours = DEMAND_END_S // 3600
    rates = [max(peak * HOURLY_DEMAND[h % 24], 1.0) for h in range(hours)]
    name = recipe["name"]
    routes = out_dir / f"{name}.rou.xml"
    trips = out_dir / f"{name}.trips.xml"
    run_tool(
        [
            tool("randomTrips.py"),
            "-n", str(net),
            "-o", str(trips),
            "-r", str(routes),
            "--seed", str(seed),
            "-b", "0",
            "-e", str(DEMAND_END_S),
            "--insertion-rate", *[f"{r:.1f}" for r in rates],
            "--min-distance", str(demand.get("min_trip_m", 300)),
            "--fringe-factor", "3",
            "--vehicle-class", "passenger",
            "--prefix", "bg",
            "--trip-attributes", 'departLane="best" departSpeed="max"',
            "--validate",
        ],
        what="randomTrips (synthetic background traffic)",
    )  # fmt: skip
    trips.unlink(missing_ok=True)
    for extra in out_dir.glob(f"{name}.rou.alt.xml"):
        extra.unlink()
    return routes


def place_stations(net_path: Path, count: int) -> list[Station]:
    """Documented rule: fuel stations on the arterial edges nearest to evenly spread points."""
    import sumolib

    net = sumolib.net.readNet(str(net_path))
    (xmin, ymin), (xmax, ymax) = net.getBBoxXY()
    candidates = [
        e
        for e in net.getEdges()
        if e.getType() == "arterial" and e.getLength() > 60 and e.allows(PATROL_VCLASS)
    ]
    candidates.sort(key=lambda e: e.getID())
    stations: list[Station] = []
    for k in range(count):
        fx = (k + 1) / (count + 1)
        tx, ty = xmin + fx * (xmax - xmin), ymin + (1 - fx) * (ymax - ymin)

        def dist(e: Any, tx: float = tx, ty: float = ty) -> float:
            (x1, y1), (x2, y2) = e.getFromNode().getCoord(), e.getToNode().getCoord()
            return float(np.hypot((x1 + x2) / 2 - tx, (y1 + y2) / 2 - ty))

        used = {s.lane.rsplit("_", 1)[0] for s in stations}
        edge = min((e for e in candidates if e.getID() not in used), key=dist)
        lane = edge.getLanes()[0]
        length = lane.getLength()
        stations.append(
            Station(
                id=f"fuel_{k}",
                lane=lane.getID(),
                start_pos=round(length * 0.3, 2),
                end_pos=round(min(length * 0.3 + 25, length - 5), 2),
                name=f"Synthetic fuel {k}",
            )
        )
    return stations


def pick_start_edges(net_path: Path, count: int = 4) -> list[str]:
    import sumolib

    net = sumolib.net.readNet(str(net_path))
    edges = sorted(
        (e for e in net.getEdges() if e.getType() == "local" and e.getLength() > 60),
        key=lambda e: e.getID(),
    )
    step = max(len(edges) // count, 1)
    return [edges[k * step].getID() for k in range(count)]


README = """# Synthetic city (embedded default)

A fictional city made by the patrol testbed so that the whole pipeline runs on a
fresh machine with no data. Built by `patrol nets build --scenario synthetic`
from `sumo_nets/synthetic/recipe.yaml`; rebuilding with the same seed gives the
same files (apart from SUMO's generated-on header).

- **Network**: {n}×{n} junctions, {spacing} m blocks; arterials every
  {every}th street (2 lanes each way, 50 km/h, signals where two arterials
  meet), collectors (40 km/h), one-way local streets alternating in direction
  (30 km/h) and one two-way diagonal avenue. Plain XML in lon/lat →
  `netconvert --proj.plain-geo --proj.utm`, centred at {lat}° N, {lon_abs}° W
  (farmland, UTM zone 18N), so lat/lon, H3 zones and maps work.
- **Background traffic**: `randomTrips.py` + `duarouter`, seed {seed},
  {peak} vehicles/h at peak with the hourly profile in `sumo_nets/synthetic.py`,
  over 32 h (SUMO time 0 = local midnight).
- **Patrol**: vType `{vtype}` (vClass `{vclass}`, HBEFA4 petrol car, {tank} l
  tank kept by the env), {stations} fuel stations on arterials (rule: the
  arterial edge nearest to evenly spaced points on the SW–NE diagonal).
- **Risk**: planted Gaussian hotspots with shift profiles (`risk/`), in the
  risk-table format of docs/risk.md, until `make run` replaces them with the
  forecast from the synthetic incident log.

Open it with `sumo-gui -c synthetic.sumocfg`.
"""


def build(recipe: dict[str, Any], *, out_dir: Path, data_dir: Path | None, seed: int) -> Path:
    """Build the synthetic city into ``out_dir``; return its scenario.yaml."""
    del data_dir  # the synthetic city needs no data
    out_dir.mkdir(parents=True, exist_ok=True)
    net = build_net(recipe, out_dir, seed)
    routes = build_demand(recipe, net, out_dir, seed)
    stations = place_stations(net, int(recipe.get("stations", 2)))
    start_edges = pick_start_edges(net)
    window = recipe["date_window"]
    start = dt.date.fromisoformat(str(window["start"]))
    end = dt.date.fromisoformat(str(window["end"]))
    write_planted_risk(recipe, net, out_dir / "risk", start=start, end=end)
    grid = recipe["grid"]
    spec = ScenarioSpec(
        name=recipe["name"],
        city=recipe["city"],
        timezone=recipe["timezone"],
        net_file=net.name,
        route_files=[routes.name],
        start_edges=start_edges,
        stations=stations,
        date_window=(start, end),
        patrol=PatrolType(tank_l=float(recipe.get("tank_l", 45))),
        extra_additional=["zones.poly.xml"],
        extra={"build": {"recipe": "synthetic", "seed": seed}},
        readme=README.format(
            n=grid["n"],
            spacing=grid["spacing_m"],
            every=grid["arterial_every"],
            lat=recipe["center_lat"],
            lon_abs=abs(float(recipe["center_lon"])),
            seed=seed,
            peak=recipe["demand"]["peak_veh_per_hour"],
            tank=recipe.get("tank_l", 45),
            stations=recipe.get("stations", 2),
            vtype=PATROL_VTYPE,
            vclass=PATROL_VCLASS,
        ),
    )
    path = write_scenario(out_dir, spec)
    refresh_zone_polygons(out_dir)  # the planted zones, filled by their risk
    return path
