"""Background traffic: random trips at a documented density, or calibrated to real counts.

Both cover SUMO time [0, DEMAND_END_S] (local midnight to 08:00 next day) with
the hourly profile :data:`HOURLY_PROFILE`, and both are seeded, so a rebuild
gives identical routes.

- :func:`random_trips`: SUMO's ``randomTrips.py`` at ``peak_density`` vehicles
  per hour per lane-km in the peak hour, scaled per hour by the profile.
- :func:`calibrated_trips`: SUMO's ``routeSampler.py`` picks routes from a
  seeded candidate set so that the number of vehicles entering each counted
  edge in each hour matches the target (AADT × hourly share);
  :func:`count_fit` reports the achieved-vs-target fit with the GEH statistic.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from patrol_sim.sumo_home import run_tool, tool
from sumo_nets.common import DEMAND_END_S

# Share of a weekday's traffic in each local hour 0..23 (sums to 1). A typical
# urban-arterial weekday profile (two peaks, 07-09 and 16-18; night low),
# rounded from the FHWA Traffic Monitoring Guide's urban weekday pattern.
HOURLY_PROFILE: tuple[float, ...] = (
    0.009, 0.006, 0.005, 0.005, 0.007, 0.015, 0.037, 0.062,
    0.067, 0.056, 0.050, 0.052, 0.055, 0.055, 0.058, 0.064,
    0.070, 0.072, 0.060, 0.046, 0.037, 0.032, 0.025, 0.015,
)  # fmt: skip

N_HOURS = DEMAND_END_S // 3600  # 32: a day and the next morning

# Vehicle attributes for background traffic: insert on the best lane at full speed.
TRIP_ATTRIBUTES = 'departLane="best" departSpeed="max"'


def hourly_shares(profile: Sequence[float] = HOURLY_PROFILE) -> list[float]:
    """Share of daily traffic in each of the 32 demand hours (hours 24-31 repeat 0-7)."""
    total = float(sum(profile))
    return [profile[h % 24] / total for h in range(N_HOURS)]


def random_trips(
    net_file: str | Path,
    out_routes: str | Path,
    *,
    peak_density: float,
    seed: int,
    min_distance_m: float = 300.0,
    fringe_factor: float = 5.0,
    prefix: str = "bg",
) -> int:
    """Write seeded random background routes; return the number of vehicles.

    ``peak_density``: vehicles inserted per hour per lane-km of road in the
    busiest hour; the other hours get ``peak_density × share(h) / max share``.
    """
    if peak_density <= 0:
        msg = f"peak_density must be > 0 vehicles/h/lane-km, got {peak_density}"
        raise ValueError(msg)
    shares = hourly_shares()
    peak = max(shares)
    densities = [f"{peak_density * s / peak:.4f}" for s in shares]
    out_routes = Path(out_routes)
    with tempfile.TemporaryDirectory(prefix="patrol-trips-") as tmp:
        trips = Path(tmp) / "trips.trips.xml"
        run_tool(
            [
                tool("randomTrips.py"),
                "-n", str(net_file),
                "-o", str(trips),
                "-r", str(out_routes),
                "-b", "0",
                "-e", str(DEMAND_END_S),
                "--insertion-density", *densities,
                "--seed", str(seed),
                "--prefix", prefix,
                "--vclass", "passenger",
                "--min-distance", str(min_distance_m),
                "--fringe-factor", str(fringe_factor),
                "--trip-attributes", TRIP_ATTRIBUTES,
                "--remove-loops",
                "--validate",
            ],
            what="randomTrips.py (background traffic)",
            cwd=tmp,
        )  # fmt: skip
    _drop_alt_file(out_routes)
    return _count_vehicles(out_routes)


def _drop_alt_file(out_routes: Path) -> None:
    alt = out_routes.with_name(out_routes.name.replace(".rou.xml", ".rou.alt.xml"))
    if alt != out_routes and alt.exists():
        alt.unlink()


def _count_vehicles(routes: Path) -> int:
    return sum(1 for _, el in ET.iterparse(routes) if el.tag == "vehicle")


# --- calibration to counts -------------------------------------------------


@dataclass(frozen=True)
class EdgeCount:
    """A daily count (vehicles/day in this edge's direction) with where it came from."""

    edge_id: str
    daily: float
    source: str  # e.g. "AADT 2024 OBJECTID 168665"


def hourly_targets(counts: Sequence[EdgeCount], *, scale: float = 1.0) -> list[dict[str, int]]:
    """Per demand hour, edge id -> target vehicles entering (rounded)."""
    shares = hourly_shares()
    return [{c.edge_id: round(c.daily * scale * shares[h]) for c in counts} for h in range(N_HOURS)]


def write_edgedata(targets: Sequence[Mapping[str, int]], path: str | Path) -> None:
    """SUMO edgeData file of hourly ``entered`` counts, routeSampler's input."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<data>"]
    for h, per_edge in enumerate(targets):
        lines.append(f'    <interval id="h{h}" begin="{h * 3600}" end="{(h + 1) * 3600}">')
        for edge_id in sorted(per_edge):
            lines.append(f'        <edge id="{edge_id}" entered="{per_edge[edge_id]}"/>')
        lines.append("    </interval>")
    lines.append("</data>")
    Path(path).write_text("\n".join(lines) + "\n")


def calibrated_trips(
    net_file: str | Path,
    out_routes: str | Path,
    *,
    counts: Sequence[EdgeCount],
    seed: int,
    scale: float = 1.0,
    candidates_per_hour: int = 600,
    counts_file: str | Path | None = None,
    prefix: str = "bg",
) -> dict[str, Any]:
    """Sample background routes that match hourly edge counts; return :func:`count_fit`.

    Candidate routes come from ``randomTrips.py`` with a strong fringe factor
    (most downtown traffic passes through); ``routeSampler.py`` then draws
    from them per hour until each counted edge's target is met.
    """
    if not counts:
        msg = f"no edge counts given for {net_file}: nothing to calibrate against"
        raise ValueError(msg)
    targets = hourly_targets(counts, scale=scale)
    out_routes = Path(out_routes)
    with tempfile.TemporaryDirectory(prefix="patrol-sampler-") as tmp:
        cand_trips = Path(tmp) / "cand.trips.xml"
        cand_routes = Path(tmp) / "cand.rou.xml"
        edgedata = Path(counts_file) if counts_file else Path(tmp) / "counts.edgedata.xml"
        write_edgedata(targets, edgedata)
        run_tool(
            [
                tool("randomTrips.py"),
                "-n", str(net_file),
                "-o", str(cand_trips),
                "-r", str(cand_routes),
                "-b", "0",
                "-e", "3600",
                "--insertion-rate", str(candidates_per_hour),
                "--seed", str(seed),
                "--vclass", "passenger",
                "--min-distance", "300",
                "--fringe-factor", "10",
                "--remove-loops",
                "--validate",
            ],
            what="randomTrips.py (candidate routes for routeSampler)",
            cwd=tmp,
        )  # fmt: skip
        run_tool(
            [
                tool("routeSampler.py"),
                "-r", str(cand_routes),
                "-d", str(edgedata),
                "-o", str(out_routes),
                "--seed", str(seed),
                "--prefix", prefix,
                "--attributes", TRIP_ATTRIBUTES,
                "--begin", "0",
                "--end", str(DEMAND_END_S),
            ],
            what="routeSampler.py (background traffic matched to counts)",
            cwd=tmp,
        )  # fmt: skip
    return count_fit(out_routes, targets)


def _departures(routes: str | Path) -> list[tuple[float, list[str]]]:
    rows: list[tuple[float, list[str]]] = []
    for _, el in ET.iterparse(routes, events=("end",)):
        if el.tag == "vehicle":
            route = el.find("route")
            edges = (route.get("edges", "") if route is not None else "").split()
            rows.append((float(el.get("depart", "0")), edges))
            el.clear()
    return rows


def geh(model: float, count: float) -> float:
    """GEH statistic of an hourly flow: sqrt(2 (M - C)^2 / (M + C)); 0 when both are 0."""
    if model + count <= 0:
        return 0.0
    return math.sqrt(2.0 * (model - count) ** 2 / (model + count))


def count_fit(routes: str | Path, targets: Sequence[Mapping[str, int]]) -> dict[str, Any]:
    """Achieved vs target: GEH per counted edge-hour and daily totals per edge.

    Achieved counts are the routes' edge entries binned by departure hour, as
    routeSampler counts them (trips here are minutes long, far shorter than
    an hour, so the hour of departure is the hour of passage up to the edges
    of the bins).
    """
    achieved: list[dict[str, int]] = [defaultdict(int) for _ in range(N_HOURS)]
    vehicles = 0
    for depart, edges in _departures(routes):
        vehicles += 1
        h = int(depart // 3600)
        if 0 <= h < N_HOURS:
            for edge in edges:
                achieved[h][edge] += 1
    gehs: list[float] = []
    per_edge: dict[str, dict[str, float]] = {}
    for h, per_hour in enumerate(targets):
        for edge_id, target in per_hour.items():
            got = achieved[h].get(edge_id, 0)
            if target > 0 or got > 0:
                gehs.append(geh(got, target))
            row = per_edge.setdefault(edge_id, {"target_day": 0.0, "achieved_day": 0.0})
            if h < 24:
                row["target_day"] += target
                row["achieved_day"] += got
    for row in per_edge.values():
        # Daily GEH on the mean hourly flow, so it reads on the usual hourly scale.
        row["geh_mean_hour"] = round(geh(row["achieved_day"] / 24, row["target_day"] / 24), 3)
    n = len(gehs)
    gehs_sorted = sorted(gehs)
    total_target = sum(r["target_day"] for r in per_edge.values())
    total_got = sum(r["achieved_day"] for r in per_edge.values())
    return {
        "vehicles": vehicles,
        "counted_edges": len(per_edge),
        "edge_hours": n,
        "geh_lt5_share": round(sum(g < 5 for g in gehs) / n, 4) if n else None,
        "geh_median": round(gehs_sorted[n // 2], 3) if n else None,
        "geh_p95": round(gehs_sorted[min(n - 1, int(0.95 * n))], 3) if n else None,
        "target_vehicle_passes_day": total_target,
        "achieved_vehicle_passes_day": total_got,
        "per_edge": {k: per_edge[k] for k in sorted(per_edge)},
    }
