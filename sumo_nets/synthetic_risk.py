"""Planted risk for the synthetic city, as the risk tables of :mod:`patrol_io.risk_tables`.

Until the forecasting stage replaces them, the synthetic city's risk comes from
a few Gaussian hotspots, each with its own hour-of-day profile (day, evening,
night), a weekly profile and a uniform background. Zones are H3 cells;
shares are static (time-averaged hotspot mass on each edge), so that
``edge_risk = zone_risk · share`` holds exactly.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import h3
import numpy as np
import pandas as pd

from patrol_io.risk_tables import (
    hourly_table,
    table_path,
    window_hours,
    write_edge_risk,
    write_risk_table,
)
from patrol_io.vehicle import PATROL_VCLASS

# Hour-of-day shapes (0..23), normalised to mean 1 below.
PROFILES = {
    "day": [0.2, 0.1, 0.1, 0.1, 0.1, 0.2, 0.4, 0.8, 1.2, 1.5, 1.8, 2.0,
            2.0, 2.0, 1.8, 1.6, 1.4, 1.2, 1.0, 0.8, 0.6, 0.5, 0.4, 0.3],
    "evening": [0.5, 0.4, 0.3, 0.2, 0.1, 0.1, 0.2, 0.3, 0.5, 0.6, 0.7, 0.8,
                0.9, 1.0, 1.1, 1.3, 1.6, 1.9, 2.2, 2.4, 2.3, 2.0, 1.5, 0.9],
    "night": [2.2, 2.3, 2.0, 1.5, 0.8, 0.4, 0.2, 0.2, 0.2, 0.2, 0.3, 0.3,
              0.4, 0.4, 0.5, 0.6, 0.8, 1.0, 1.3, 1.6, 1.9, 2.1, 2.3, 2.3],
    "flat": [1.0] * 24,
}  # fmt: skip
WEEKDAY = [0.95, 0.97, 0.98, 1.00, 1.08, 1.10, 0.92]  # Monday..Sunday


def _profile(name: str) -> np.ndarray:
    p = np.asarray(PROFILES[name], dtype=float)
    return p / p.mean()


def write_planted_risk(
    recipe: dict[str, Any], net_path: Path, risk_dir: Path, *, start: dt.date, end: dt.date
) -> dict[str, Path]:
    import sumolib

    net = sumolib.net.readNet(str(net_path))
    edges = [e for e in net.getEdges() if e.allows(PATROL_VCLASS)]
    ids = [e.getID() for e in edges]
    mid = np.array(
        [np.mean(np.asarray(e.getShape()), axis=0) for e in edges], dtype=float
    )  # net XY
    length = np.array([e.getLength() for e in edges])
    # sumolib converts in place: pass copies
    lon, lat = (np.asarray(v) for v in net.convertXY2LonLat(mid[:, 0].copy(), mid[:, 1].copy()))
    res = int(recipe.get("h3_resolution", 9))
    zone_of_edge = np.array([h3.latlng_to_cell(a, o, res) for a, o in zip(lat, lon, strict=True)])

    (xmin, ymin), (xmax, ymax) = net.getBBoxXY()
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    spots = recipe["hotspots"]
    # phi[k, e]: hotspot k's mass on edge e (density at midpoint x length), sums to 1 over e
    phi = np.empty((len(spots), len(edges)))
    for k, s in enumerate(spots):
        d2 = (mid[:, 0] - cx - s["dx_m"]) ** 2 + (mid[:, 1] - cy - s["dy_m"]) ** 2
        phi[k] = np.exp(-d2 / (2 * s["sigma_m"] ** 2)) * length
        phi[k] /= phi[k].sum()
    psi = length / length.sum()
    weights = np.array([s["weight"] for s in spots], dtype=float)
    weights /= weights.sum()
    bg = float(recipe.get("background_rate", 0.1))

    zones, zinv = np.unique(zone_of_edge, return_inverse=True)
    nz = len(zones)

    def per_zone(v: np.ndarray) -> np.ndarray:
        return np.bincount(zinv, weights=v, minlength=nz)

    big_phi = np.stack([per_zone(phi[k]) for k in range(len(spots))])  # [K, Z]
    big_psi = per_zone(psi)  # [Z]

    hours = window_hours(start.isoformat(), end.isoformat(), recipe["timezone"])
    hod = hours.hour.to_numpy()
    dow = hours.dayofweek.to_numpy()
    per_hour = float(recipe.get("incidents_per_day", 40)) / 24.0
    week = np.asarray(WEEKDAY)[dow]
    # A[k, t]: hotspot k's expected severity-weighted incidents in hour t (whole city)
    amp = np.stack([_profile(s.get("profile", "flat"))[hod] for s in spots]) * weights[:, None]
    amp *= (1 - bg) * per_hour * week[None, :]
    bgt = bg * per_hour * week
    zone_risk = amp.T @ big_phi + bgt[:, None] * big_psi[None, :]  # [T, Z]

    # static shares: time-averaged composition of each edge inside its zone
    mean_amp = amp.mean(axis=1)
    edge_mass = mean_amp @ phi + bgt.mean() * psi
    share = edge_mass / per_zone(edge_mass)[zinv]

    edge_zone = pd.DataFrame({"edge_id": ids, "zone_id": zones[zinv], "share": share})
    zone_table = hourly_table("zone_risk", zones, hours, zone_risk.T)
    return {
        "zone_risk": write_risk_table("zone_risk", zone_table, table_path(risk_dir, "zone_risk")),
        "edge_zone": write_risk_table("edge_zone", edge_zone, table_path(risk_dir, "edge_zone")),
        "edge_risk": write_edge_risk(zone_table, edge_zone, table_path(risk_dir, "edge_risk")),
    }
