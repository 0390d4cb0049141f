"""The data stage end to end, as functions the CLI and ``make run`` call.

- :func:`synthetic_incidents_for_scenario`: the synthetic MPD-schema log for a
  built scenario (bbox and block points from its net), ingested like DC.
- :func:`risk_from_incidents`: zones over the scenario's net, snapping, KDE
  edge shares and hour-of-week rates fitted on the given dates, and the three
  risk tables (:mod:`patrol_io.risk_tables`) written into ``<scenario_dir>/risk/``.
- :func:`tensors_from_incidents`: the zone × hour :class:`HourlyTensor`.

Dates are inclusive local calendar dates (``fit_end=2024-09-30`` fits
through 23:59 of that day, in the scenario's timezone).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from forecasting.space import risk_tables as rt
from forecasting.space.net_geometry import read_net
from forecasting.space.snap import (
    DEFAULT_BANDWIDTH_M,
    DEFAULT_LENGTH_PRIOR,
    DEFAULT_MAX_SNAP_M,
    edge_zone_shares,
    snap_incidents,
)
from forecasting.space.zones import DEFAULT_H3_RES, Zones, admin_zones, h3_zones_for_net
from patrol_io.risk_tables import (
    check_edge_zone,
    table_path,
    window_hours,
    write_edge_risk,
    write_risk_table,
    write_table,
)
from patrol_io.scenario_file import read_scenario_file

SCENARIO_KEYS = ("net", "timezone")  # what the data stage needs of scenario.yaml


class PipelineError(ValueError):
    """A scenario folder or incidents file the data stage cannot use."""


def read_scenario(scenario_dir: str | Path) -> dict[str, Any]:
    """The scenario's scenario.yaml, with the keys the data stage needs."""
    return read_scenario_file(scenario_dir, required=SCENARIO_KEYS)


def _day_start(date: str | pd.Timestamp, tz: str) -> pd.Timestamp:
    return pd.Timestamp(pd.Timestamp(date).date()).tz_localize(tz)


def _day_after(date: str | pd.Timestamp, tz: str) -> pd.Timestamp:
    return (pd.Timestamp(pd.Timestamp(date).date()) + pd.Timedelta(days=1)).tz_localize(tz)


def read_incidents(path: str | Path) -> pd.DataFrame:
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: incidents file not found; make it with `patrol data ingest`"
        raise PipelineError(msg)
    df = pd.read_parquet(path)
    need = ["incident_id", "time", "lat", "lon", "severity"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        msg = f"{path}: columns {missing} missing; expected the schema of forecasting/incidents/schema.py"
        raise PipelineError(msg)
    return df


class _Clock:
    """Wall seconds per stage, for the summary."""

    def __init__(self) -> None:
        self.t = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = round(now - self.t, 3)
        self.t = now


@dataclass
class RiskOutputs:
    paths: dict[str, Path]
    summary: dict[str, Any] = field(default_factory=dict)


def risk_from_incidents(
    scenario_dir: str | Path,
    incidents_parquet: str | Path,
    *,
    fit_start: str,
    fit_end: str,
    window_start: str | None = None,
    window_end: str | None = None,
    h3_res: int = DEFAULT_H3_RES,
    out_dir: str | Path | None = None,
    max_snap_m: float = DEFAULT_MAX_SNAP_M,
    bandwidth_m: float = DEFAULT_BANDWIDTH_M,
    length_prior: float = DEFAULT_LENGTH_PRIOR,
    shrink_weeks: float = 0.0,
) -> RiskOutputs:
    """Write zone_risk, edge_zone, edge_risk (+ zones, adjacency, summary) for a scenario.

    ``out_dir`` defaults to ``<scenario_dir>/risk``; the window defaults to the
    scenario's ``date_window``. Nothing outside ``out_dir`` is changed.
    """
    scenario_dir = Path(scenario_dir)
    spec = read_scenario(scenario_dir)
    tz = str(spec["timezone"])
    window = spec.get("date_window") or {}
    ws = window_start or window.get("start")
    we = window_end or window.get("end")
    if ws is None or we is None:
        msg = f"{scenario_dir}: scenario.yaml has no date_window: pass window_start/window_end"
        raise PipelineError(msg)
    out = Path(out_dir) if out_dir is not None else scenario_dir / "risk"
    net = read_net(scenario_dir / str(spec["net"]))
    incidents = read_incidents(incidents_parquet)
    f0, f1 = _day_start(fit_start, tz), _day_after(fit_end, tz)
    if f1 <= f0:
        msg = f"fit range {fit_start}..{fit_end} is empty: fit_end must not precede fit_start"
        raise PipelineError(msg)

    clock = _Clock()
    zones = h3_zones_for_net(net, res=h3_res)
    clock.lap("zones")
    edge_zone = edge_zone_shares(
        net,
        zones,
        incidents,
        fit_start=f0,
        fit_end=f1,
        bandwidth_m=bandwidth_m,
        length_prior=length_prior,
        max_distance_m=max_snap_m,
    )
    check_edge_zone(edge_zone)
    clock.lap("edge_zone")
    zone_of = zones.assign(incidents["lon"].to_numpy(), incidents["lat"].to_numpy())
    rates = rt.fit_hour_of_week(
        incidents,
        zone_of,
        zones.zone_ids,
        fit_start=f0,
        fit_end=f1,
        timezone=tz,
        shrink_weeks=shrink_weeks,
    )
    hours = window_hours(str(ws), str(we), tz)
    zone_risk = rt.zone_risk_table(rates, hours)
    clock.lap("zone_risk")
    snap = snap_incidents(incidents, net, max_distance_m=max_snap_m)
    clock.lap("snap")

    paths = {
        "edge_risk": write_edge_risk(zone_risk, edge_zone, table_path(out, "edge_risk")),
    }
    clock.lap("edge_risk")
    paths |= {
        "zone_risk": write_risk_table("zone_risk", zone_risk, table_path(out, "zone_risk")),
        "edge_zone": write_risk_table("edge_zone", edge_zone, table_path(out, "edge_zone")),
        "zones": zones.save(out / "zones.parquet"),
        "zone_adjacency": write_table(zones.adjacency_table(), out / "zone_adjacency.parquet"),
        "snap": write_table(snap.table.drop(columns=["x", "y"]), out / "snap.parquet"),
    }
    times = pd.to_datetime(incidents["time"], utc=True)
    in_fit = (times >= f0) & (times < f1)
    summary = {
        "scenario": str(scenario_dir),
        "incidents": str(incidents_parquet),
        "timezone": tz,
        "fit": {"start": str(f0), "end_exclusive": str(f1), "incidents": int(in_fit.sum())},
        "window": {"start": str(hours[0]), "last_hour": str(hours[-1]), "hours": len(hours)},
        "zones": {"kind": "h3", "h3_res": h3_res, "count": len(zones.zone_ids)},
        "edges": {"drivable": len(net.edges), "in_edge_zone": int(edge_zone["edge_id"].nunique())},
        "snap": {"max_distance_m": max_snap_m, **snap.counts},
        "incidents_outside_zones": int(sum(z is None for z in zone_of)),
        "kde_bandwidth_m": bandwidth_m,
        "length_prior": length_prior,
        "shrink_weeks": shrink_weeks,
        "method": "hour-of-week historical average (forecasting/space/risk_tables.py)",
        "seconds": clock.laps,
    }
    (out / "risk_summary.json").write_text(json.dumps(summary, indent=2))
    paths["summary"] = out / "risk_summary.json"
    return RiskOutputs(paths=paths, summary=summary)


def zones_for(
    *,
    scenario_dir: str | Path | None = None,
    city: str | None = None,
    level: str = "h3",
    h3_res: int = DEFAULT_H3_RES,
    data_dir: str | Path | None = None,
) -> Zones:
    """The zone layer: H3 over a scenario's net, H3 over a city outline, or admin units."""
    if scenario_dir is not None and level == "h3":
        spec = read_scenario(scenario_dir)
        return h3_zones_for_net(read_net(Path(scenario_dir) / str(spec["net"])), res=h3_res)
    if city is None:
        msg = "zones need a scenario folder (--scenario-dir) or a city (--city dc|seattle)"
        raise PipelineError(msg)
    if data_dir is None:
        msg = f"{city} zones need the boundary files: pass --data-dir or set PATROL_DATA_DIR"
        raise PipelineError(msg)
    if level == "h3":
        from forecasting.space.zones import city_outline, h3_zones_for_polygon

        return h3_zones_for_polygon(city_outline(city, data_dir=data_dir), res=h3_res)
    return admin_zones(city, level, data_dir=data_dir)


def tensors_from_incidents(
    incidents_parquet: str | Path,
    *,
    out: str | Path,
    start: str,
    end: str,
    timezone: str | None = None,
    scenario_dir: str | Path | None = None,
    city: str | None = None,
    level: str = "h3",
    h3_res: int = DEFAULT_H3_RES,
    data_dir: str | Path | None = None,
) -> Path:
    """Zone × hour tensor (counts, severity, categories, calendar) for [start, end] dates."""
    from forecasting.space.build_tensors import build_hourly_tensor

    zones = zones_for(
        scenario_dir=scenario_dir, city=city, level=level, h3_res=h3_res, data_dir=data_dir
    )
    incidents = read_incidents(incidents_parquet)
    tz = timezone
    if tz is None and scenario_dir is not None:
        tz = str(read_scenario(scenario_dir)["timezone"])
    if tz is None:
        tz = str(incidents["timezone"].dropna().iloc[0]) if "timezone" in incidents else None
    if tz is None:
        msg = f"{incidents_parquet}: no timezone column; pass --timezone"
        raise PipelineError(msg)
    tensor = build_hourly_tensor(
        incidents, zones, start=_day_start(start, tz), end=_day_after(end, tz), timezone=tz
    )
    path = tensor.save(out)
    zones.save(Path(out).with_suffix(".zones.parquet"))
    return path


def synthetic_incidents_for_scenario(
    scenario_dir: str | Path | None,
    *,
    start: str,
    end: str,
    seed: int = 0,
    out_csv: str | Path,
    incidents_parquet: str | Path | None = None,
    bbox: tuple[float, float, float, float] | None = None,
    timezone: str | None = None,
    **params: Any,
) -> dict[str, Path]:
    """The synthetic MPD-schema CSV, and (if asked) its ingested parquet.

    Over a built scenario (its net's bounding box and block points, its
    timezone) or, with ``scenario_dir`` None, over ``bbox`` (W, S, E, N degrees).
    """
    from forecasting.incidents.synthetic import (
        SynthParams,
        block_points_from_net,
        write_synthetic_log,
    )

    blocks = None
    if scenario_dir is not None:
        spec = read_scenario(scenario_dir)
        net_path = Path(scenario_dir) / str(spec["net"])
        bbox = read_net(net_path).bbox_lonlat()
        blocks = block_points_from_net(net_path)
        timezone = timezone or str(spec["timezone"])
    elif bbox is None:
        msg = "synthetic incidents need a scenario folder or a bbox (W,S,E,N)"
        raise PipelineError(msg)
    if timezone is not None:
        params["timezone"] = timezone
    p = SynthParams(bbox=bbox, start=start, end=end, seed=seed, **params)
    csv, _ = write_synthetic_log(out_csv, p, block_points_lonlat=blocks)
    paths = {"csv": csv}
    if incidents_parquet is not None:
        from forecasting.incidents.ingest import ingest, write_outputs

        result = ingest("synthetic", [csv], strict=True)
        write_outputs(result, incidents_parquet)
        paths["incidents"] = Path(incidents_parquet)
    return paths
