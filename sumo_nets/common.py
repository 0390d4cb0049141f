"""Writing the files every built scenario has (docs/scenario.md).

Builders (synthetic, OSM, DC GIS) make a net and background routes; this
module adds the patrol vehicle type, the stations, the ``.sumocfg``,
``scenario.yaml`` and the scenario README, so every scenario looks alike.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

from patrol_io.scenario_file import DEFAULT_RISK_TABLES, write_scenario_file
from patrol_io.vehicle import PATROL_VCLASS, PATROL_VTYPE

DEFAULT_EMISSION_CLASS = "HBEFA4/PC_petrol_Euro-6ab"
# Demand covers a day plus the next morning, so the MIDNIGHT shift (23-07) fits.
DEMAND_END_S = 32 * 3600


@dataclass(frozen=True)
class Station:
    """A fuel station: a parkingArea tagged patrol.station=fuel (the env refuels there)."""

    id: str
    lane: str
    start_pos: float
    end_pos: float
    name: str = ""


DEFAULT_SIM: dict[str, Any] = {"step_length": 1.0, "time_to_teleport": 300}
"""SUMO options of a scenario's .sumocfg (``rerouting_period_s`` adds SUMO's rerouting device;
``routing``, SUMO option -> value, adds routing options: ROUTING_OPTIONS)."""

# The routing options a recipe may set (traffic.routing): the profile's
# (docs/networks.md, "Profile") measured what each does to speed and traffic.
ROUTING_OPTIONS = frozenset({
    "routing-algorithm", "device.rerouting.threads",
    "device.rerouting.adaptation-interval", "device.rerouting.adaptation-steps",
})  # fmt: skip


@dataclass
class PatrolType:
    """The patrol AV: a SUMO vType of vClass authority, with a tank the env keeps."""

    tank_l: float = 45.0
    emission_class: str = DEFAULT_EMISSION_CLASS
    fuel_density_g_l: float = 745.0  # petrol
    max_speed: float = 16.67  # m/s (60 km/h); lanes cap it further

    def xml(self, *, keep_route: bool = False) -> str:
        """``keep_route``: where background traffic reroutes, the patrol must not (the env routes it)."""
        no_device = (
            '        <param key="has.rerouting.device" value="false"/>\n' if keep_route else ""
        )
        return (
            f'    <vType id="{PATROL_VTYPE}" vClass="{PATROL_VCLASS}" emissionClass="{self.emission_class}"'
            f' speedFactor="1" speedDev="0" maxSpeed="{self.max_speed}" color="0,0,255">\n'
            f"        <!-- tank capacity in litres: the env keeps the tank from SUMO's HBEFA fuel rate -->\n"
            f'        <param key="patrol.tank_l" value="{self.tank_l}"/>\n'
            f'        <param key="patrol.fuel_density_g_l" value="{self.fuel_density_g_l}"/>\n'
            f'        <param key="patrol.energy" value="fuel"/>\n'
            f"{no_device}"
            "    </vType>\n"
        )


@dataclass
class ScenarioSpec:
    """What a builder knows once net and routes exist."""

    name: str
    city: str
    timezone: str
    net_file: str  # relative to the scenario folder
    route_files: list[str]
    start_edges: list[str]
    stations: list[Station]
    date_window: tuple[dt.date, dt.date]
    patrol: PatrolType = field(default_factory=PatrolType)
    extra_additional: list[str] = field(default_factory=list)  # e.g. zones.poly.xml
    risk: dict[str, str] | None = None
    incidents: str | None = None
    sim: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_SIM))
    extra: dict[str, Any] = field(default_factory=dict)  # free-form, kept in scenario.yaml
    readme: str = ""


def patrol_additional_xml(
    patrol: PatrolType, stations: Sequence[Station], *, keep_route: bool = False
) -> str:
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<!-- Patrol vehicle type and stations. Edit by hand: the env re-reads it on load. -->",
        '<additional xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/additional_file.xsd">',
        patrol.xml(keep_route=keep_route).rstrip("\n"),
    ]
    for st in stations:
        name = f" name={quoteattr(st.name)}" if st.name else ""
        lines.append(
            f'    <parkingArea id="{st.id}" lane="{st.lane}" startPos="{st.start_pos:.2f}"'
            f' endPos="{st.end_pos:.2f}" roadsideCapacity="2"{name}>\n'
            '        <param key="patrol.station" value="fuel"/>\n'
            "    </parkingArea>"
        )
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def sumocfg_xml(spec: ScenarioSpec) -> str:
    adds = ",".join(["patrol.add.xml", *spec.extra_additional])
    step = spec.sim.get("step_length", 1.0)
    ttt = spec.sim.get("time_to_teleport", 300)
    period = spec.sim.get("rerouting_period_s")
    extra = "".join(f'        <{k} value="{v}"/>\n' for k, v in spec.sim.get("routing", {}).items())
    rerouting = (
        '        <device.rerouting.probability value="1"/>\n'
        f'        <device.rerouting.period value="{period}"/>\n'
        if period
        else ""
    )
    routing = f"    <routing>\n{rerouting}{extra}    </routing>\n" if rerouting or extra else ""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<configuration>\n"
        "    <input>\n"
        f'        <net-file value="{spec.net_file}"/>\n'
        f'        <route-files value="{",".join(spec.route_files)}"/>\n'
        f'        <additional-files value="{adds}"/>\n'
        "    </input>\n"
        "    <time>\n"
        '        <begin value="0"/>\n'
        f'        <step-length value="{step}"/>\n'
        "    </time>\n"
        "    <processing>\n"
        f'        <time-to-teleport value="{ttt}"/>\n'
        "    </processing>\n"
        f"{routing}"
        "    <random_number>\n"
        '        <seed value="42"/>\n'
        "    </random_number>\n"
        "</configuration>\n"
    )


def write_scenario(out_dir: str | Path, spec: ScenarioSpec) -> Path:
    """Write patrol.add.xml, <name>.sumocfg, scenario.yaml and README.md; return scenario.yaml."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    reroutes = bool(spec.sim.get("rerouting_period_s"))
    add_xml = patrol_additional_xml(spec.patrol, spec.stations, keep_route=reroutes)
    (out / "patrol.add.xml").write_text(add_xml)
    cfg_name = f"{spec.name}.sumocfg"
    (out / cfg_name).write_text(sumocfg_xml(spec))
    doc: dict[str, Any] = {
        "name": spec.name,
        "city": spec.city,
        "timezone": spec.timezone,
        "date_window": {
            "start": spec.date_window[0].isoformat(),
            "end": spec.date_window[1].isoformat(),
        },
        "sumocfg": cfg_name,
        "net": spec.net_file,
        "routes": list(spec.route_files),
        "additional": ["patrol.add.xml", *spec.extra_additional],
        "demand_end_s": DEMAND_END_S,
        "patrol": {"vtype": PATROL_VTYPE, "start_edges": list(spec.start_edges)},
        "risk": spec.risk or dict(DEFAULT_RISK_TABLES),
        "incidents": spec.incidents,
        "sim": dict(spec.sim),
        **spec.extra,
    }
    path = write_scenario_file(out, doc)
    if spec.readme:
        (out / "README.md").write_text(spec.readme)
    return path
