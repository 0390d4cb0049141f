"""Incidents onto SUMO edges: nearest drivable edge, and each edge's KDE share of its zone.

Why: the patrol drives edges, the forecaster predicts zones; the ``edge_zone``
table (DESIGN.md) is the bridge. Everything here works in the net's own metric
coordinates (``<location projParameter netOffset>``), converted with pyproj in
one vectorised call, and uses STRtree / KD-tree queries, so DC's 29 k
incidents onto a city net take seconds. See ``docs/risk.md`` for the defaults.
"""

from __future__ import annotations

import gzip
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pyproj
import shapely
from scipy.spatial import cKDTree

from patrol_io.vehicle import PATROL_VCLASS

if TYPE_CHECKING:
    from forecasting.space.zones import Zones

# An incident farther than this from every drivable edge is counted as
# ``too_far`` and not snapped: MPD/SPD locations are block centroids on the
# street centreline, so a real block point lies within a few metres of a road;
# 60 m allows for wide avenues, medians and divided carriageways.
DEFAULT_MAX_SNAP_M = 60.0
# Gaussian KDE bandwidth along the roads (metres). Small: locations are block
# centroids and crime repeats at exactly those points (DESIGN.md).
DEFAULT_BANDWIDTH_M = 25.0
# Mixing weight of road length in an edge's share, so an edge with no history is
# not invisible to the patrol: share = (1 - a) * kde + a * length.
DEFAULT_LENGTH_PRIOR = 0.05
NON_DRIVING_FUNCTIONS = {"internal", "crossing", "walkingarea"}


class NetReadError(ValueError):
    """A SUMO net that cannot be used for snapping (not georeferenced, no drivable edges)."""


@dataclass
class NetGeometry:
    """Drivable edges of a SUMO net as LineStrings in net coordinates (metres)."""

    path: Path
    edges: pd.DataFrame  # edge_id, from_node, to_node, length_m
    lines: np.ndarray  # shapely LineStrings, aligned with ``edges``
    proj_parameter: str
    net_offset: tuple[float, float]
    conv_boundary: tuple[float, float, float, float]
    _to_xy: pyproj.Transformer = field(repr=False, default=None)  # type: ignore[assignment]
    _to_lonlat: pyproj.Transformer = field(repr=False, default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        crs = pyproj.CRS.from_proj4(self.proj_parameter)
        self._to_xy = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self._to_lonlat = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def lonlat_to_xy(self, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y = self._to_xy.transform(np.asarray(lon, float), np.asarray(lat, float))
        return np.asarray(x) + self.net_offset[0], np.asarray(y) + self.net_offset[1]

    def xy_to_lonlat(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lon, lat = self._to_lonlat.transform(
            np.asarray(x, float) - self.net_offset[0], np.asarray(y, float) - self.net_offset[1]
        )
        return np.asarray(lon), np.asarray(lat)

    def bbox_lonlat(self) -> tuple[float, float, float, float]:
        """(min_lon, min_lat, max_lon, max_lat) of the net's convBoundary."""
        x0, y0, x1, y1 = self.conv_boundary
        lon, lat = self.xy_to_lonlat(np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1]))
        return float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())

    def area_polygon_xy(self, *, buffer_m: float = 0.0) -> shapely.Polygon:
        """The network's area: convex hull of its drivable edges, optionally buffered."""
        hull = shapely.convex_hull(shapely.multipoints(shapely.get_coordinates(self.lines)))
        return hull.buffer(buffer_m) if buffer_m else hull

    def edge_midpoints_xy(self) -> tuple[np.ndarray, np.ndarray]:
        pts = shapely.line_interpolate_point(self.lines, 0.5, normalized=True)
        return shapely.get_x(pts), shapely.get_y(pts)


def _lane_allows(lane: ET.Element, vclass: str) -> bool:
    allow = lane.get("allow")
    if allow is not None:
        names = allow.split()
        return vclass in names or "all" in names
    disallow = lane.get("disallow")
    if disallow is not None:
        names = disallow.split()
        return vclass not in names and "all" not in names
    return True


def _parse_shape(text: str) -> list[tuple[float, float]]:
    pts = []
    for pair in text.split():
        xy = pair.split(",")
        pts.append((float(xy[0]), float(xy[1])))
    return pts


def read_net(path: str | Path, *, vclass: str = PATROL_VCLASS) -> NetGeometry:
    """Read the drivable (``vclass``-allowing) edges and the projection of a SUMO net.

    A streaming XML parse (not sumolib's full object graph): a city net reads in
    about a second. An edge is drivable when any of its lanes allows ``vclass``.
    """
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    rows: list[tuple[str, str, str, float]] = []
    lines: list[shapely.LineString] = []
    location: dict[str, str] = {}
    with opener(path, "rb") as fh:
        for _event, el in ET.iterparse(fh, events=("end",)):
            tag = el.tag
            if tag == "location":
                location = dict(el.attrib)
            elif tag == "edge":
                func = el.get("function", "normal")
                if func not in NON_DRIVING_FUNCTIONS:
                    lanes = el.findall("lane")
                    good = [ln for ln in lanes if _lane_allows(ln, vclass)]
                    if good:
                        # the middle allowed lane: two-way streets keep their two sides apart
                        shape_text = good[len(good) // 2].get("shape") or el.get("shape", "")
                        pts = _parse_shape(shape_text)
                        if len(pts) >= 2:
                            length = max(float(ln.get("length", 0.0)) for ln in good)
                            rows.append(
                                (el.get("id", ""), el.get("from", ""), el.get("to", ""), length)
                            )
                            lines.append(shapely.LineString(pts))
                el.clear()
            elif tag in ("junction", "connection", "tlLogic", "roundabout"):
                el.clear()
    proj = location.get("projParameter", "!")
    if not location or proj in ("", "!"):
        msg = (
            f"{path}: the net is not georeferenced (<location projParameter> is "
            f"{proj!r}); rebuild it with netconvert --proj.utm or --proj so lon/lat map onto it"
        )
        raise NetReadError(msg)
    if not rows:
        msg = f"{path}: no edge allows vClass {vclass!r}; check the lanes' allow/disallow"
        raise NetReadError(msg)
    off = [float(v) for v in location.get("netOffset", "0,0").split(",")]
    cb = [float(v) for v in location.get("convBoundary", "0,0,0,0").split(",")]
    edges = pd.DataFrame(rows, columns=["edge_id", "from_node", "to_node", "length_m"])
    return NetGeometry(
        path=path,
        edges=edges,
        lines=np.array(lines, dtype=object),
        proj_parameter=proj,
        net_offset=(off[0], off[1]),
        conv_boundary=(cb[0], cb[1], cb[2], cb[3]),
    )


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


@dataclass
class EdgeSamples:
    """Points every ``spacing`` metres along each edge (mid-points of equal pieces)."""

    edge_index: np.ndarray  # [S] index into NetGeometry.edges
    x: np.ndarray
    y: np.ndarray
    ds: np.ndarray  # [S] metres of road each sample stands for


def sample_edges(net: NetGeometry, *, spacing_m: float) -> EdgeSamples:
    geom_len = shapely.length(net.lines)
    n_pieces = np.maximum(1, np.ceil(geom_len / spacing_m).astype(int))
    edge_index = np.repeat(np.arange(len(net.lines)), n_pieces)
    starts = np.cumsum(n_pieces) - n_pieces
    k = np.arange(len(edge_index)) - np.repeat(starts, n_pieces)
    frac = (k + 0.5) / n_pieces[edge_index]
    pts = shapely.line_interpolate_point(net.lines[edge_index], frac, normalized=True)
    ds = (net.edges["length_m"].to_numpy() / n_pieces)[edge_index]
    return EdgeSamples(edge_index, shapely.get_x(pts), shapely.get_y(pts), ds)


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
