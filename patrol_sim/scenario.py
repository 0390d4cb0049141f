"""Loading a built scenario, with errors that name the file and what to do.

A scenario is a folder of plain SUMO XML plus ``scenario.yaml``
(docs/scenario.md). Researchers edit these files by hand, so loading checks
everything the environment relies on and reports every problem at once.
"""

from __future__ import annotations

import datetime as dt
import xml.etree.ElementTree as ET
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from patrol_io.scenario_file import (
    SCHEMA_VERSION,
    ScenarioError,
    read_scenario_file,
    risk_table_paths,
    scenario_file,
)
from patrol_io.vehicle import PATROL_VCLASS, PATROL_VTYPE

REQUIRED_KEYS = ("name", "timezone", "date_window", "sumocfg", "net", "routes", "patrol", "risk")


@dataclass(frozen=True)
class StationInfo:
    id: str
    lane: str
    edge: str
    start_pos: float
    end_pos: float


@dataclass
class PatrolSpec:
    vtype: str
    vclass: str
    tank_l: float
    fuel_density_g_l: float
    max_speed: float
    start_edges: list[str]


@dataclass
class Scenario:
    root: Path
    name: str
    city: str
    timezone: str
    date_window: tuple[dt.date, dt.date]
    sumocfg: Path
    net: Path
    routes: list[Path]
    additional: list[Path]
    patrol: PatrolSpec
    stations: list[StationInfo]
    risk: dict[str, Path]
    incidents: Path | None
    sim: dict[str, Any]
    demand_end_s: float
    raw: dict[str, Any] = field(repr=False, default_factory=dict)

    def dates(self) -> list[dt.date]:
        start, end = self.date_window
        return [start + dt.timedelta(days=k) for k in range((end - start).days + 1)]


def _parse_xml(path: Path, problems: list[str]) -> ET.Element | None:
    if not path.exists():
        problems.append(f"{path}: file missing")
        return None
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        problems.append(
            f"{path}: malformed XML at line {line}, column {col}: {exc.msg if hasattr(exc, 'msg') else exc}"
        )
        return None


def _check_wellformed(path: Path, problems: list[str]) -> None:
    """Stream the file through expat with no handlers and report the first syntax error.

    Routes can be large (dc-downtown: 88 MB): building no elements makes this
    6x faster than ElementTree's iterparse.
    """
    import xml.parsers.expat as expat

    if not path.exists():
        problems.append(f"{path}: file missing")
        return
    parser = expat.ParserCreate()
    try:
        with open(path, "rb") as fh:
            parser.ParseFile(fh)
    except expat.ExpatError as exc:
        problems.append(
            f"{path}: malformed XML at line {exc.lineno}, column {exc.offset + 1}: "
            f"{expat.errors.messages[exc.code]}"
        )


def load_scenario(path: str | Path, *, check_reachability: bool = True) -> Scenario:
    """Load and validate ``path`` (a scenario folder or its scenario.yaml)."""
    yaml_path = scenario_file(path)
    root = yaml_path.parent
    doc = read_scenario_file(yaml_path)
    problems: list[str] = []
    missing = [k for k in REQUIRED_KEYS if k not in doc]
    if missing:
        raise ScenarioError(f"{yaml_path}: missing keys: {', '.join(missing)}")
    if doc.get("schema_version") != SCHEMA_VERSION:
        problems.append(
            f"{yaml_path}: schema_version {doc.get('schema_version')!r} is not {SCHEMA_VERSION}; "
            "rebuild the scenario with this version of the testbed"
        )
    try:
        window = (
            dt.date.fromisoformat(str(doc["date_window"]["start"])),
            dt.date.fromisoformat(str(doc["date_window"]["end"])),
        )
    except (KeyError, TypeError, ValueError):
        problems.append(f"{yaml_path}: date_window needs start and end as YYYY-MM-DD")
        window = (dt.date.min, dt.date.min)

    sumocfg = root / doc["sumocfg"]
    net = root / doc["net"]
    routes = [root / r for r in doc["routes"]]
    additional = [root / a for a in doc.get("additional", ["patrol.add.xml"])]
    _parse_xml(sumocfg, problems)
    if net.exists():
        _check_wellformed(net, problems)
    else:
        problems.append(f"{net}: network file missing (named by 'net' in {yaml_path})")
    for r in routes:
        _check_wellformed(r, problems)

    patrol_doc = doc["patrol"] or {}
    vtype_id = patrol_doc.get("vtype", PATROL_VTYPE)
    start_edges = list(patrol_doc.get("start_edges") or [])
    patrol: PatrolSpec | None = None
    stations: list[StationInfo] = []
    for add in additional:
        add_root = _parse_xml(add, problems)
        if add_root is None:
            continue
        for vt in add_root.iter("vType"):
            if vt.get("id") != vtype_id:
                continue
            params = {p.get("key"): p.get("value") for p in vt.iter("param")}
            vclass = vt.get("vClass", "passenger")
            if vclass != PATROL_VCLASS:
                problems.append(
                    f"{add}: vType {vtype_id!r} has vClass {vclass!r}; "
                    f"the patrol must be {PATROL_VCLASS!r}"
                )
            try:
                tank = float(params.get("patrol.tank_l") or 45.0)
                density = float(params.get("patrol.fuel_density_g_l") or 745.0)
                vmax = float(vt.get("maxSpeed", "16.67"))
            except ValueError:
                problems.append(
                    f"{add}: vType {vtype_id!r}: patrol.tank_l / maxSpeed must be numbers"
                )
                tank, density, vmax = 45.0, 745.0, 16.67
            if tank <= 0:
                problems.append(f"{add}: vType {vtype_id!r}: patrol.tank_l must be > 0")
            patrol = PatrolSpec(vtype_id, vclass, tank, density, vmax, start_edges)
        for pa in add_root.iter("parkingArea"):
            params = {p.get("key"): p.get("value") for p in pa.iter("param")}
            if params.get("patrol.station") == "fuel":
                lane = pa.get("lane", "")
                stations.append(
                    StationInfo(
                        id=pa.get("id", ""),
                        lane=lane,
                        edge=lane.rsplit("_", 1)[0],
                        start_pos=float(pa.get("startPos") or 0.0),
                        end_pos=float(pa.get("endPos") or 0.0),
                    )
                )
    if patrol is None:
        names = ", ".join(str(a) for a in additional)
        problems.append(
            f'{names}: patrol vehicle type {vtype_id!r} not found; add a <vType id="{vtype_id}" '
            f'vClass="{PATROL_VCLASS}" …> (see docs/scenario.md)'
        )
    if not stations:
        problems.append(
            f"{root / 'patrol.add.xml'}: no fuel station: add a <parkingArea …> with "
            '<param key="patrol.station" value="fuel"/>'
        )
    if not start_edges:
        problems.append(f"{yaml_path}: patrol.start_edges is empty")

    risk = risk_table_paths(root, doc, defaults=False)
    for key in ("edge_risk",):
        if key not in risk:
            problems.append(f"{yaml_path}: risk.{key} missing")
        elif not risk[key].exists():
            problems.append(
                f"{risk[key]}: risk table missing; make the risk tables with `patrol data risk "
                f"--scenario-dir {root} --incidents INCIDENTS.parquet --fit-start D --fit-end D` "
                "(or add the city in one go with `patrol city add`, docs/networks.md), or write "
                "them in the format of docs/risk.md"
            )
    incidents = root / doc["incidents"] if doc.get("incidents") else None
    if incidents is not None and not incidents.exists():
        problems.append(f"{incidents}: incident file named in {yaml_path} is missing")

    if problems:
        raise ScenarioError("scenario problems:\n  - " + "\n  - ".join(problems))

    assert patrol is not None
    scenario = Scenario(
        root=root,
        name=str(doc["name"]),
        city=str(doc.get("city", doc["name"])),
        timezone=str(doc["timezone"]),
        date_window=window,
        sumocfg=sumocfg,
        net=net,
        routes=routes,
        additional=additional,
        patrol=patrol,
        stations=stations,
        risk=risk,
        incidents=incidents,
        sim=dict(doc.get("sim") or {}),
        demand_end_s=float(doc.get("demand_end_s", 32 * 3600)),
        raw=doc,
    )
    if check_reachability:
        from patrol_sim.network import RoadNetwork

        validate_against_net(scenario, RoadNetwork.load(scenario.net))
    return scenario


def validate_against_net(scenario: Scenario, road: Any) -> None:
    """Start edges and station lanes exist, and a station is reachable and left again."""
    problems: list[str] = []
    add = scenario.root / "patrol.add.xml"
    for e in scenario.patrol.start_edges:
        if e not in road.index:
            problems.append(
                f"{scenario_file(scenario.root)}: start edge {e!r} is not a drivable edge of {scenario.net.name}"
            )
    good_stations = []
    for st in scenario.stations:
        if st.edge not in road.index:
            problems.append(
                f"{add}: station {st.id!r} is on lane {st.lane!r}, not on a drivable edge of {scenario.net.name}"
            )
        else:
            good_stations.append(st)
    if not problems and good_stations:
        for e in scenario.patrol.start_edges:
            fwd = _reachable(road, road.index[e], forward=True)
            back = _reachable(road, road.index[e], forward=False)
            ok = [
                st
                for st in good_stations
                if road.index[st.edge] in fwd and road.index[st.edge] in back
            ]
            if not ok:
                problems.append(
                    f"{add}: no station reachable from start edge {e!r} and back "
                    f"(stations: {', '.join(s.id for s in good_stations)}); move a station onto the "
                    "network's main connected part"
                )
    if problems:
        raise ScenarioError("scenario problems:\n  - " + "\n  - ".join(problems))


def _reachable(road: Any, start: int, *, forward: bool) -> set[int]:
    nbrs = road.succ if forward else road.pred
    seen = {start}
    queue = deque([start])
    while queue:
        u = queue.popleft()
        for v in nbrs[u]:
            if v not in seen:
                seen.add(v)
                queue.append(v)
    return seen
