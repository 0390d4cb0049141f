"""The road network's geometry: a SUMO net's drivable edges as lines, its projection, samples along it.

Why its own module: snapping, zones over a network, synthetic incidents and the
evaluation all need the same picture of the net, in its own metric coordinates
(``<location projParameter netOffset>``), converted with pyproj in one
vectorised call.
"""

from __future__ import annotations

import gzip
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyproj
import shapely

from patrol_io.vehicle import PATROL_VCLASS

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
