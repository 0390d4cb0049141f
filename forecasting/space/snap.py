"""Incidents onto SUMO edges: nearest drivable edge, and each edge's KDE share of its zone.

Why: the patrol drives edges, the forecaster predicts zones; the ``edge_zone``
risk table (:mod:`patrol_io.risk_tables`) is the bridge. Everything here works in
the net's metric coordinates (:mod:`forecasting.space.net_geometry`) and uses
STRtree / KD-tree queries, so DC's 29 k incidents onto a city net take seconds.
See ``docs/risk.md`` for the defaults.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import shapely
from scipy.spatial import cKDTree

from forecasting.space.defaults import DEFAULT_BANDWIDTH_M, DEFAULT_MAX_SNAP_M
from forecasting.space.net_geometry import EdgeSamples, NetGeometry, sample_edges
from forecasting.space.zones import Zones

# Mixing weight of road length in an edge's share, so an edge with no history is
# not invisible to the patrol: share = (1 - a) * kde + a * length.
DEFAULT_LENGTH_PRIOR = 0.05


@dataclass
class SnapResult:
    """Per-incident snapping outcome plus the counts the summary reports."""

    table: pd.DataFrame  # incident_id, status, edge_id, distance_m, pos_m, x, y
    counts: dict[str, int]
    max_distance_m: float

    @property
    def snapped(self) -> pd.DataFrame:
        return self.table[self.table["status"] == "snapped"]


def snap_incidents(
    incidents: pd.DataFrame,
    net: NetGeometry,
    *,
    max_distance_m: float = DEFAULT_MAX_SNAP_M,
    area_buffer_m: float | None = None,
) -> SnapResult:
    """Snap each incident inside the net's area to its nearest drivable edge.

    ``status`` is ``snapped``, ``too_far`` (inside the area but farther than
    ``max_distance_m`` from every drivable edge) or ``outside_area`` (beyond the
    convex hull of the drivable edges buffered by ``area_buffer_m``, default
    ``max_distance_m``). Nothing is dropped: every input row has a status.
    """
    buffer = max_distance_m if area_buffer_m is None else area_buffer_m
    x, y = net.lonlat_to_xy(incidents["lon"].to_numpy(), incidents["lat"].to_numpy())
    pts = shapely.points(x, y)
    area = net.area_polygon_xy(buffer_m=buffer)
    shapely.prepare(area)
    inside = shapely.contains_xy(area, x, y)
    n = len(incidents)
    status = np.where(inside, "too_far", "outside_area").astype(object)
    edge_idx = np.full(n, -1, dtype=np.int64)
    dist = np.full(n, np.nan)
    tree = shapely.STRtree(net.lines)
    in_idx = np.flatnonzero(inside)
    if len(in_idx):
        (q, t), d = tree.query_nearest(
            pts[in_idx], max_distance=max_distance_m, return_distance=True, all_matches=False
        )
        hit = in_idx[q]
        edge_idx[hit] = t
        dist[hit] = d
        status[hit] = "snapped"
    ok = edge_idx >= 0
    pos = np.full(n, np.nan)
    if ok.any():
        pos[ok] = shapely.line_locate_point(net.lines[edge_idx[ok]], pts[ok])
    edge_ids = np.where(ok, net.edges["edge_id"].to_numpy()[np.maximum(edge_idx, 0)], None)
    table = pd.DataFrame(
        {
            "incident_id": incidents["incident_id"].to_numpy()
            if "incident_id" in incidents
            else np.arange(n).astype(str),
            "status": status,
            "edge_id": edge_ids,
            "distance_m": dist,
            "pos_m": pos,
            "x": x,
            "y": y,
        }
    )
    counts = {
        "rows": n,
        **{s: int((status == s).sum()) for s in ("snapped", "too_far", "outside_area")},
    }
    return SnapResult(table=table, counts=counts, max_distance_m=max_distance_m)


def kde_edge_mass(
    net: NetGeometry,
    x: np.ndarray,
    y: np.ndarray,
    weights: np.ndarray,
    samples: EdgeSamples,
    *,
    bandwidth_m: float = DEFAULT_BANDWIDTH_M,
    fallback_sample: np.ndarray | None = None,
) -> np.ndarray:
    """Each incident's weight spread over nearby road samples by a Gaussian kernel.

    Each incident's kernel is normalised over the road samples within 3
    bandwidths, so its whole weight lands on the roads (mass is conserved);
    an incident with no sample that close puts its weight on
    ``fallback_sample`` (its snapped edge's nearest sample) if given. Returns
    the mass per sample [S].
    """
    mass = np.zeros(len(samples.x))
    if len(x) == 0:
        return mass
    s_tree = cKDTree(np.column_stack([samples.x, samples.y]))
    i_tree = cKDTree(np.column_stack([x, y]))
    pairs = i_tree.sparse_distance_matrix(s_tree, 3.0 * bandwidth_m, output_type="coo_matrix")
    k = np.exp(-0.5 * (pairs.data / bandwidth_m) ** 2) * samples.ds[pairs.col]
    norm = np.bincount(pairs.row, weights=k, minlength=len(x))
    good = norm[pairs.row] > 0
    contrib = np.where(good, weights[pairs.row] * k / np.where(good, norm[pairs.row], 1.0), 0.0)
    mass += np.bincount(pairs.col, weights=contrib, minlength=len(mass))
    lonely = norm == 0
    if lonely.any():
        if fallback_sample is None:
            _, nearest = s_tree.query(np.column_stack([x[lonely], y[lonely]]))
        else:
            nearest = fallback_sample[lonely]
        mass += np.bincount(nearest, weights=weights[lonely], minlength=len(mass))
    return mass


def edge_zone_shares(
    net: NetGeometry,
    zones: Zones,
    incidents: pd.DataFrame,
    *,
    fit_start: pd.Timestamp,
    fit_end: pd.Timestamp,
    bandwidth_m: float = DEFAULT_BANDWIDTH_M,
    length_prior: float = DEFAULT_LENGTH_PRIOR,
    max_distance_m: float = DEFAULT_MAX_SNAP_M,
    weight: str = "severity",
) -> pd.DataFrame:
    """The ``edge_zone`` table: (edge_id, zone_id, share), shares of a zone summing to 1.

    Only incidents with ``fit_start <= time < fit_end`` are used (no leakage
    from test months). Road samples are assigned to zones by location, so an
    edge crossing a zone boundary appears in each zone with its own piece. A
    zone's share of an edge is ``(1 - length_prior) * kde + length_prior *
    length``, both normalised within the zone; a zone with no fitted mass gets
    length shares.
    """
    times = pd.to_datetime(incidents["time"], utc=True)
    start = pd.Timestamp(fit_start)
    end = pd.Timestamp(fit_end)
    start = start.tz_localize("UTC") if start.tzinfo is None else start
    end = end.tz_localize("UTC") if end.tzinfo is None else end
    fit = incidents[(times >= start) & (times < end)]
    spacing = max(2.0, min(10.0, bandwidth_m / 2.5))
    samples = sample_edges(net, spacing_m=spacing)
    s_lon, s_lat = net.xy_to_lonlat(samples.x, samples.y)
    s_zone = zones.assign(s_lon, s_lat)
    snap = snap_incidents(fit, net, max_distance_m=max_distance_m)
    ok = snap.table["status"].to_numpy() == "snapped"
    w = fit[weight].to_numpy(float)[ok] if weight in fit else np.ones(int(ok.sum()))
    mass = kde_edge_mass(
        net,
        snap.table["x"].to_numpy()[ok],
        snap.table["y"].to_numpy()[ok],
        w,
        samples,
        bandwidth_m=bandwidth_m,
    )
    df = pd.DataFrame(
        {"edge": samples.edge_index, "zone_id": s_zone, "mass": mass, "length": samples.ds}
    )
    df = df[df["zone_id"].notna()]
    g = df.groupby(["zone_id", "edge"], sort=True)[["mass", "length"]].sum().reset_index()
    zsum = g.groupby("zone_id")[["mass", "length"]].transform("sum")
    kde = np.where(zsum["mass"] > 0, g["mass"] / zsum["mass"].where(zsum["mass"] > 0, 1.0), np.nan)
    length = g["length"] / zsum["length"]
    share = np.where(np.isnan(kde), length, (1.0 - length_prior) * kde + length_prior * length)
    out = pd.DataFrame(
        {
            "edge_id": net.edges["edge_id"].to_numpy()[g["edge"].to_numpy()].astype(str),
            "zone_id": g["zone_id"].astype(str).to_numpy(),
            "share": share.astype(float),
        }
    )
    out = out[out["share"] > 0].reset_index(drop=True)
    # renormalise after dropping zero shares (float exactness of the contract)
    out["share"] = out["share"] / out.groupby("zone_id")["share"].transform("sum")
    return out
