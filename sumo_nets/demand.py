"""Background traffic: random trips at a documented density, or calibrated to real counts.

Both cover SUMO time [0, DEMAND_END_S] (local midnight to 08:00 next day) with
the hourly profile :data:`HOURLY_PROFILE`, and both are seeded, so a rebuild
gives identical routes.

- :func:`random_trips`: SUMO's ``randomTrips.py`` at ``peak_density`` vehicles
  per hour per lane-km in the peak hour, scaled per hour by the profile.
- :func:`calibrated_trips`: routes from a seeded candidate set get flows
  (weighted non-negative least squares, an equivalent of SUMO's
  ``routeSampler.py`` that scales to a downtown's daily volume) so that the
  vehicles entering each counted edge each hour match the target
  (AADT × hourly share);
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

from patrol_io.sumo_home import run_tool, tool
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
    max_distance_m: float | None = None,
    fringe_factor: float = 5.0,
    routed: bool = True,
    prefix: str = "bg",
) -> int:
    """Write seeded random background routes; return the number of vehicles.

    ``peak_density``: vehicles inserted per hour per lane-km of road in the
    busiest hour; the other hours get ``peak_density × share(h) / max share``.
    ``max_distance_m`` caps the straight-line trip length (city-wide nets:
    urban trips are a few km, and routing time grows with it).
    ``routed=False`` writes trips that SUMO routes when each vehicle departs
    (for city-wide nets, where routing all 32 h up front takes many minutes).
    """
    if peak_density <= 0:
        msg = f"peak_density must be > 0 vehicles/h/lane-km, got {peak_density}"
        raise ValueError(msg)
    shares = hourly_shares()
    peak = max(shares)
    densities = [f"{peak_density * s / peak:.4f}" for s in shares]
    net_file = Path(net_file).resolve()  # the tools run in a temporary folder
    out_routes = Path(out_routes).resolve()
    with tempfile.TemporaryDirectory(prefix="patrol-trips-") as tmp:
        trips = Path(tmp) / "trips.trips.xml" if routed else out_routes
        route_args = ["-r", str(out_routes), "--validate"] if routed else ["--no-validate"]
        route_args += ["--duarouter-routing-algorithm", "astar"] if routed else []
        run_tool(
            [
                tool("randomTrips.py"),
                "-n", str(net_file),
                "-o", str(trips),
                *route_args,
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
                *(["--max-distance", str(max_distance_m)] if max_distance_m else []),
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
    return sum(1 for _, el in ET.iterparse(routes) if el.tag in ("vehicle", "trip"))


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
    candidates: int = 4000,
    counts_file: str | Path | None = None,
    prefix: str = "bg",
) -> dict[str, Any]:
    """Background routes whose hourly edge entries match the counts; return :func:`count_fit`.

    An equivalent of SUMO's ``routeSampler.py`` that scales to a downtown's
    daily volume (routeSampler's greedy draw is quadratic in vehicles ×
    routes): candidate routes come from ``randomTrips.py`` (fringe factor 10,
    so most traffic passes through, as downtown); :func:`fit_route_flows`
    gives each route a daily flow by GEH-weighted non-negative least squares
    against the daily counts; each hour gets ``flow × share(h)`` vehicles
    (seeded stochastic rounding) at seeded uniform times within the hour.
    """
    if not counts:
        msg = f"no edge counts given for {net_file}: nothing to calibrate against"
        raise ValueError(msg)
    targets = hourly_targets(counts, scale=scale)
    if counts_file is not None:
        write_edgedata(targets, counts_file)
    net_file = Path(net_file).resolve()  # the tools run in a temporary folder
    out_routes = Path(out_routes).resolve()
    with tempfile.TemporaryDirectory(prefix="patrol-calib-") as tmp:
        cand_trips = Path(tmp) / "cand.trips.xml"
        cand_routes = Path(tmp) / "cand.rou.xml"
        run_tool(
            [
                tool("randomTrips.py"),
                "-n", str(net_file),
                "-o", str(cand_trips),
                "-r", str(cand_routes),
                "-b", "0",
                "-e", "3600",
                "--insertion-rate", str(candidates),
                "--seed", str(seed),
                "--vclass", "passenger",
                "--min-distance", "500",
                "--fringe-factor", "10",
                "--remove-loops",
                "--validate",
            ],
            what="randomTrips.py (candidate routes for the count fit)",
            cwd=tmp,
        )  # fmt: skip
        routes = _unique_routes(cand_routes)
    daily = {c.edge_id: c.daily * scale for c in counts}
    flows = fit_route_flows(routes, daily)
    write_route_flows(routes, flows, out_routes, seed=seed, prefix=prefix)
    fit = count_fit(out_routes, targets)
    fit["candidate_routes"] = len(routes)
    fit["routes_used"] = int((flows > 0).sum())
    fit["scale"] = scale
    if scale != 1.0:  # GEH depends on volume: the same routes against the counts as counted
        unscaled = count_fit(out_routes, hourly_targets(counts))
        fit["vs_unscaled_counts"] = {k: v for k, v in unscaled.items() if k != "per_edge"}
    return fit


def _unique_routes(route_file: Path) -> list[list[str]]:
    seen: dict[tuple[str, ...], None] = {}
    for _, edges in _departures(route_file):
        if edges:
            seen.setdefault(tuple(edges), None)
    return [list(r) for r in seen]


def fit_route_flows(routes: Sequence[Sequence[str]], daily: Mapping[str, float]) -> Any:
    """Daily vehicles per route so counted edges get their counts: weighted NNLS.

    Rows are weighted by 1 / sqrt(count + 10), so the fit minimises about
    the sum of squared GEH-like errors rather than absolute ones (big
    arterials do not drown small streets). Uncounted edges are free.
    """
    import numpy as np
    import scipy.sparse as sp
    from scipy.optimize import lsq_linear

    edge_ids = sorted(daily)
    row_of = {e: i for i, e in enumerate(edge_ids)}
    rows, cols = [], []
    for j, r in enumerate(routes):
        for e in set(r):
            i = row_of.get(e)
            if i is not None:
                rows.append(i)
                cols.append(j)
    c = np.array([daily[e] for e in edge_ids], dtype=float)
    w = 1.0 / np.sqrt(c + 10.0)
    a = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(edge_ids), len(routes)))
    aw = sp.diags(w) @ a
    res = lsq_linear(aw, c * w, bounds=(0.0, np.inf), method="trf", lsmr_tol="auto", max_iter=200)
    return np.maximum(res.x, 0.0)


def write_route_flows(
    routes: Sequence[Sequence[str]], flows: Any, out: Path, *, seed: int, prefix: str
) -> int:
    """Vehicles per hour = daily flow × share(h), stochastically rounded; seeded departures."""
    import numpy as np

    rng = np.random.default_rng(seed)
    shares = hourly_shares()
    used = [j for j in range(len(routes)) if flows[j] > 0]
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
    for j in used:
        lines.append(f'    <route id="{prefix}_r{j}" edges="{" ".join(routes[j])}"/>')
    n = 0
    for h in range(N_HOURS):
        expected = np.array([flows[j] * shares[h] for j in used])
        whole = np.floor(expected)
        k = (whole + (rng.random(len(used)) < expected - whole)).astype(int)
        route_idx = np.repeat(np.array(used, dtype=int), k)
        times = np.sort(h * 3600 + rng.random(len(route_idx)) * 3600)
        rng.shuffle(route_idx)
        for t, j in zip(times, route_idx, strict=True):
            lines.append(
                f'    <vehicle id="{prefix}{n}" depart="{t:.2f}" route="{prefix}_r{j}" '
                f"{TRIP_ATTRIBUTES}/>"
            )
            n += 1
    lines.append("</routes>")
    out.write_text("\n".join(lines) + "\n")
    return n


def iter_vehicle_routes(routes: str | Path):  # type: ignore[no-untyped-def]
    """(depart, edges) of every vehicle, whether its route is inline or a named <route>."""
    named: dict[str, list[str]] = {}
    for _, el in ET.iterparse(routes, events=("end",)):
        if el.tag == "route" and el.get("id") and el.get("edges") is not None:
            named[el.get("id", "")] = el.get("edges", "").split()
        elif el.tag == "vehicle":
            inline = el.find("route")
            if inline is not None:
                edges = inline.get("edges", "").split()
            else:
                edges = named.get(el.get("route", ""), [])
            yield float(el.get("depart", "0")), edges
            el.clear()


def _departures(routes: str | Path) -> list[tuple[float, list[str]]]:
    return list(iter_vehicle_routes(routes))


def geh(model: float, count: float) -> float:
    """GEH statistic of an hourly flow: sqrt(2 (M - C)^2 / (M + C)); 0 when both are 0."""
    if model + count <= 0:
        return 0.0
    return math.sqrt(2.0 * (model - count) ** 2 / (model + count))


def count_fit(routes: str | Path, targets: Sequence[Mapping[str, int]]) -> dict[str, Any]:
    """Achieved vs target: GEH per counted edge-hour and daily totals per edge.

    Achieved counts are the routes' edge entries binned by departure hour (as
    routeSampler counts them) (trips here are minutes long, far shorter than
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
