"""A new city from an OSM extract and a crime file, to a scenario an agent can train on.

`patrol city add` runs, in order, the stages a user would otherwise call one by one —
each is still its own command, and a refusal names it:

1. build the scenario (``patrol nets build-osm``: :func:`sumo_nets.osm.build_from_file`);
2. risk tables, by the ``risk`` chosen:
   - ``hour-of-week`` (with crime files): ingest them (``patrol data ingest``), then
     snap, zones and hour-of-week rates over the fit dates (``patrol data risk``);
   - ``synthetic``: a synthetic incident log over the net (``patrol data synth``), then
     the same risk stage;
   - ``uniform``: the same risk on every edge (no crime data at all);
3. the traffic recording the trainers' ``replay`` mode needs (``patrol nets traffic``);
4. a report of what was made: junctions, km, incidents snapped, how concentrated the
   risk is, the background traffic's volume (``city_report.json``).

Without crime files the risk must be chosen (``--risk synthetic|uniform``): a city
never gets made-up risk silently.
"""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

RISK_MODES = ("hour-of-week", "synthetic", "uniform")
REPORT_FILE = "city_report.json"
CRIME_DIR = "crime"
UNIFORM_RISK = 0.01  # expected severity-weighted incidents per edge-hour of the uniform fallback


class CityError(ValueError):
    """A city that cannot be added as asked; the message names the flag or command to use."""


@dataclass
class CityRequest:
    """What `patrol city add` was asked for (its flags)."""

    osm: Path
    name: str
    out_dir: Path
    crime: list[Path] = field(default_factory=list)
    crime_schema: str | None = None
    risk: str | None = None  # default: hour-of-week with crime files; else refused
    fit_start: str | None = None
    fit_end: str | None = None
    bbox: str | None = None
    city: str | None = None
    tz: str | None = None
    dates: str | None = None
    shifts: tuple[str, ...] = ("DAY", "EVENING", "MIDNIGHT")
    traffic_hours: float | None = None
    data_dir: Path | None = None
    seed: int = 0

    def risk_mode(self) -> str:
        """The risk chosen, checked before anything is built."""
        if self.crime and self.risk not in (None, "hour-of-week"):
            msg = f"--risk {self.risk} makes the risk without crime data: drop --crime or --risk"
            raise CityError(msg)
        if self.crime and self.crime_schema is None:
            msg = "--crime needs --city-schema dc|seattle (the file's schema, for the ingest)"
            raise CityError(msg)
        mode = self.risk or ("hour-of-week" if self.crime else None)
        if mode is None:
            msg = (
                f"{self.name}: no crime data given. Pass --crime FILE… --city-schema dc|seattle "
                "for risk from real incidents, or choose a fallback explicitly: --risk synthetic "
                "(a synthetic incident log over the net) or --risk uniform (the same risk on "
                "every edge); docs/networks.md"
            )
            raise CityError(msg)
        if mode == "hour-of-week" and not self.crime:
            msg = "--risk hour-of-week needs --crime FILE… (or --risk synthetic|uniform)"
            raise CityError(msg)
        if mode not in RISK_MODES:
            raise CityError(f"--risk {mode!r}: choose one of {list(RISK_MODES)}")
        return mode


def add_city(req: CityRequest, *, say: Any = print) -> dict[str, Any]:
    """Build, risk, traffic and report for ``req``; returns the report (also in the folder)."""
    import time

    from sumo_nets import osm

    mode = req.risk_mode()
    laps: dict[str, float] = {}
    t0 = time.perf_counter()
    scenario_yaml = osm.build_from_file(
        req.osm, name=req.name, bbox=req.bbox, out_dir=req.out_dir, data_dir=req.data_dir,
        seed=req.seed, city=req.city, tz=req.tz, dates=req.dates,
    )  # fmt: skip
    sdir = scenario_yaml.parent
    laps["build"] = time.perf_counter() - t0
    say(f"built {sdir} ({laps['build']:.1f} s)")

    t0 = time.perf_counter()
    risk = _risk(req, sdir, mode)
    laps["risk"] = time.perf_counter() - t0
    say(f"risk tables ({mode}) in {sdir / 'risk'} ({laps['risk']:.1f} s)")

    t0 = time.perf_counter()
    _record(req, sdir)
    laps["traffic"] = time.perf_counter() - t0
    say(f"traffic recording of {', '.join(req.shifts)} ({laps['traffic']:.1f} s)")

    report = city_report(sdir, risk_mode=mode, risk_summary=risk, seconds=laps)
    (sdir / REPORT_FILE).write_text(json.dumps(report, indent=2) + "\n")
    return report


def _risk(req: CityRequest, sdir: Path, mode: str) -> dict[str, Any]:
    """The risk tables of ``mode``; the risk stage's summary (empty for uniform)."""
    from patrol_io.scenario_file import read_scenario_file

    doc = read_scenario_file(sdir)
    start = dt.date.fromisoformat(str(doc["date_window"]["start"]))
    end = dt.date.fromisoformat(str(doc["date_window"]["end"]))
    if mode == "uniform":
        from patrol_io.risk_tables import WINDOW_TAIL_HOURS
        from patrol_sim.risk import write_uniform_edge_risk

        hours = ((end - start).days + 1) * 24 + WINDOW_TAIL_HOURS
        write_uniform_edge_risk(sdir, start.isoformat(), hours=hours, risk=UNIFORM_RISK)
        return {}
    fit_start, fit_end = _fit_range(req, start)
    crime = sdir / CRIME_DIR
    incidents = crime / "incidents.parquet"
    if mode == "synthetic":
        from forecasting.pipeline import synthetic_incidents_for_scenario

        synthetic_incidents_for_scenario(
            sdir, start=fit_start, end=end.isoformat(), seed=req.seed,
            out_csv=crime / "synthetic.csv.gz", incidents_parquet=incidents,
        )  # fmt: skip
    else:
        from forecasting.incidents.ingest import ingest, write_outputs

        assert req.crime_schema is not None  # risk_mode checked it
        result = ingest(req.crime_schema, req.crime, data_dir=req.data_dir)
        write_outputs(result, incidents)
    return _risk_tables(sdir, incidents, fit_start, fit_end, mode)


def _fit_range(req: CityRequest, window_start: dt.date) -> tuple[str, str]:
    """``--fit-start/--fit-end``, else the year before the scenario's window."""
    if (req.fit_start is None) != (req.fit_end is None):
        raise CityError("give both --fit-start and --fit-end, or neither (the year before)")
    if req.fit_start is not None and req.fit_end is not None:
        return req.fit_start, req.fit_end
    day = min(window_start.day, 28) if window_start.month == 2 else window_start.day  # 29 Feb
    first = window_start.replace(year=window_start.year - 1, day=day)
    return first.isoformat(), (window_start - dt.timedelta(days=1)).isoformat()


def _risk_tables(
    sdir: Path, incidents: Path, fit_start: str, fit_end: str, mode: str
) -> dict[str, Any]:
    """`patrol data risk` on the scenario; refuses a fit with no incident on its roads."""
    from forecasting.pipeline import risk_from_incidents
    from sumo_nets.zone_polys import refresh_zone_polygons

    res = risk_from_incidents(sdir, incidents, fit_start=fit_start, fit_end=fit_end)
    snapped = int(res.summary["snap"].get("snapped", 0))
    if res.summary["fit"]["incidents"] == 0 or snapped == 0:
        for path in res.paths.values():  # tables of no incident would read as a quiet city
            path.unlink(missing_ok=True)
        msg = (
            f"{incidents}: {res.summary['fit']['incidents']} incidents in the fit dates "
            f"{fit_start}..{fit_end}, {snapped} of all within "
            f"{res.summary['snap']['max_distance_m']:g} m of the roads: the crime data does not "
            "cover this area or these dates. Pick --fit-start/--fit-end inside the file's "
            "years, or choose a fallback explicitly with --risk synthetic or --risk uniform"
        )
        raise CityError(msg)
    refresh_zone_polygons(sdir, written=res.paths["zone_risk"])
    return res.summary


def _record(req: CityRequest, sdir: Path) -> None:
    from patrol_sim.traffic import record_traffic

    record_traffic(sdir, shifts=req.shifts, seed=req.seed, hours=req.traffic_hours)


def city_report(
    sdir: Path, *, risk_mode: str, risk_summary: dict[str, Any], seconds: dict[str, float]
) -> dict[str, Any]:
    """What a city add made: network size, incidents snapped, risk concentration, traffic."""
    import numpy as np
    import pandas as pd

    from patrol_io.risk_tables import read_risk_table
    from patrol_io.scenario_file import read_scenario_file, risk_table_paths
    from patrol_sim.traffic import SPEEDS_FILE, TRAFFIC_DIR

    doc = read_scenario_file(sdir)
    net = json.loads((sdir / "network_report.json").read_text())
    edge_risk = read_risk_table("edge_risk", risk_table_paths(sdir)["edge_risk"])
    per_edge = edge_risk.groupby("edge_id")["risk"].sum().sort_values(ascending=False)
    total = float(per_edge.sum())
    top = max(1, int(np.ceil(0.1 * len(per_edge))))
    speeds = pd.read_parquet(sdir / TRAFFIC_DIR / SPEEDS_FILE)
    traffic = {
        shift: {
            "vehicle_hours": round(float(g["sampledSeconds"].sum()) / 3600, 1),
            "edge_entries": int(g["entered"].sum()),
        }
        for shift, g in speeds.groupby("shift")
    }
    snap = risk_summary.get("snap", {})
    return {
        "scenario": doc["name"],
        "folder": str(sdir),
        "timezone": doc["timezone"],
        "date_window": doc["date_window"],
        "junctions": net["junctions"],
        "edges": net["edges"],
        "km_centreline": net["km_centreline"],
        "risk": {
            "mode": risk_mode,
            "fit": risk_summary.get("fit"),
            "incidents_snapped": snap.get("snapped"),
            "incidents_too_far": snap.get("too_far"),
            "edges_with_risk": int((per_edge > 0).sum()),
            "top10pct_edges_risk_share": round(float(per_edge.iloc[:top].sum()) / total, 3)
            if total > 0
            else None,
        },
        "traffic": {"vehicles": net["vehicles"], "recorded": traffic},
        "seconds": {k: round(v, 1) for k, v in seconds.items()},
    }


def report_lines(report: dict[str, Any]) -> list[str]:
    """The report as a user reads it, and the commands that come next."""
    risk, traffic = report["risk"], report["traffic"]
    w = report["date_window"]
    lines = [
        f"{report['scenario']}: {report['junctions']} junctions, {report['edges']} edges, "
        f"{report['km_centreline']} km of street; {report['timezone']}, {w['start']}..{w['end']}",
        f"risk ({risk['mode']}): {risk['edges_with_risk']} edges with risk, the top 10 % of "
        f"edges carry {risk['top10pct_edges_risk_share']} of it"
        + (f"; {risk['incidents_snapped']} incidents snapped" if risk["incidents_snapped"] else ""),
        f"traffic: {traffic['vehicles']} vehicles a day; recorded "
        + ", ".join(f"{s} {v['vehicle_hours']} veh·h" for s, v in traffic["recorded"].items()),
        f"next: patrol agents train --algo ddqn --scenario {report['folder']}",
    ]
    return lines
