"""Zones, the forecasting graph's nodes: H3 hexagons over a network, or admin polygons.

Why two kinds: H3 cells are city-agnostic (the same model runs in DC, Seattle
or the synthetic city), admin units (DC wards/PSAs/clusters, Seattle
beats/MCPP) are what fairness and police operations are reported over.
Adjacency goes to the forecaster: hex neighbours, shared boundaries, or road
connections (an edge whose two ends lie in different zones).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import geopandas as gpd
import h3
import numpy as np
import pandas as pd
import scipy.sparse as sp
import shapely
import shapely.geometry

from forecasting.incidents.ingest.seattle import OUTSIDE_BEAT
from forecasting.space.defaults import DEFAULT_H3_RES
from forecasting.space.net_geometry import NetGeometry, sample_edges

# city -> level -> (file under data_dir, property holding the zone label)
ADMIN_LAYERS: dict[str, dict[str, tuple[str, str]]] = {
    "dc": {
        "ward": ("dc/boundaries/dc_wards_2022.geojson", "WARD"),
        "ward2012": ("dc/boundaries/dc_wards_2012.geojson", "WARD"),
        "psa": ("dc/boundaries/dc_police_service_areas.geojson", "PSA"),
        "district": ("dc/boundaries/dc_police_districts.geojson", "DISTRICT"),
        "neighborhood_cluster": ("dc/boundaries/dc_neighborhood_clusters.geojson", "NAME"),
    },
    "seattle": {
        "beat": ("seattle/boundaries/seattle_police_beats_2018-present.geojson", "beat"),
        "mcpp": ("seattle/boundaries/seattle_mcpp_boundaries.geojson", "NEIGHBORHOOD"),
    },
}


class ZoneError(ValueError):
    """Zones that cannot be built (unknown level, missing file, empty area)."""


@dataclass
class Zones:
    """A zone layer: ``gdf`` has zone_id (str), geometry (WGS84), area_km2, lat, lon."""

    kind: str  # "h3" or an admin level name
    gdf: gpd.GeoDataFrame
    h3_res: int | None = None

    @property
    def zone_ids(self) -> list[str]:
        return self.gdf["zone_id"].tolist()

    def assign(self, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """Zone id of each point (object array, None outside every zone)."""
        lon = np.asarray(lon, float)
        lat = np.asarray(lat, float)
        out = np.full(len(lon), None, dtype=object)
        if self.kind == "h3":
            known = set(self.gdf["zone_id"])
            res = int(self.h3_res or DEFAULT_H3_RES)
            good = np.isfinite(lon) & np.isfinite(lat)
            for i in np.flatnonzero(good):
                c = h3.latlng_to_cell(lat[i], lon[i], res)
                if c in known:
                    out[i] = c
            return out
        tree = shapely.STRtree(self.gdf.geometry.to_numpy())
        pts = shapely.points(lon, lat)
        p_idx, z_idx = tree.query(pts, predicate="intersects")
        # a point on a shared border goes to the first zone listed (stable)
        order = np.lexsort((z_idx, p_idx))
        p_idx, z_idx = p_idx[order], z_idx[order]
        first = np.r_[True, p_idx[1:] != p_idx[:-1]]
        out[p_idx[first]] = self.gdf["zone_id"].to_numpy()[z_idx[first]]
        return out

    def adjacency(self, *, method: str = "auto", net: Any = None) -> sp.csr_matrix:
        """Symmetric 0/1 adjacency without self loops, in ``zone_ids`` order.

        ``method``: ``hex`` (H3 neighbours), ``boundary`` (polygons that share a
        border, within 1 m), ``roads`` (a drivable edge of ``net`` runs from one
        zone into the other), ``auto`` (hex for H3, else boundary).
        """
        if method == "auto":
            method = "hex" if self.kind == "h3" else "boundary"
        ids = self.zone_ids
        index = {z: i for i, z in enumerate(ids)}
        rows: list[int] = []
        cols: list[int] = []
        if method == "hex":
            for z in ids:
                for nb in h3.grid_ring(z, 1):
                    j = index.get(nb)
                    if j is not None:
                        rows.append(index[z])
                        cols.append(j)
        elif method == "boundary":
            geoms = self.gdf.to_crs(self.gdf.estimate_utm_crs()).geometry.to_numpy()
            tree = shapely.STRtree(geoms)
            a, b = tree.query(shapely.buffer(geoms, 1.0), predicate="intersects")
            keep = a != b
            rows, cols = a[keep].tolist(), b[keep].tolist()
        elif method == "roads":
            if net is None:
                msg = "zone adjacency by roads needs the SUMO net (net=read_net(...))"
                raise ZoneError(msg)
            starts = shapely.get_point(net.lines, 0)
            ends = shapely.get_point(net.lines, -1)
            lon0, lat0 = net.xy_to_lonlat(shapely.get_x(starts), shapely.get_y(starts))
            lon1, lat1 = net.xy_to_lonlat(shapely.get_x(ends), shapely.get_y(ends))
            z0, z1 = self.assign(lon0, lat0), self.assign(lon1, lat1)
            for a_, b_ in zip(z0, z1, strict=True):
                if a_ is not None and b_ is not None and a_ != b_:
                    rows += [index[a_], index[b_]]
                    cols += [index[b_], index[a_]]
        else:
            msg = f"unknown adjacency method {method!r}: use hex, boundary, roads or auto"
            raise ZoneError(msg)
        n = len(ids)
        m = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
        m = ((m + m.T) > 0).astype(np.float32)
        m.setdiag(0)
        m.eliminate_zeros()
        return m.tocsr()

    def adjacency_table(self, **kw: Any) -> pd.DataFrame:
        """Adjacency as (zone_a, zone_b) rows, each pair both ways."""
        m = self.adjacency(**kw).tocoo()
        ids = np.array(self.zone_ids, dtype=object)
        return pd.DataFrame({"zone_a": ids[m.row], "zone_b": ids[m.col]})

    def save(self, path: str | Path) -> Path:
        """GeoParquet with zone_id, area_km2, lat, lon, geometry (and kind/res metadata)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        gdf = self.gdf.copy()
        gdf["kind"] = self.kind
        gdf["h3_res"] = -1 if self.h3_res is None else self.h3_res
        gdf.to_parquet(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Zones:
        gdf = gpd.read_parquet(path)
        kind = str(gdf["kind"].iloc[0])
        res = int(gdf["h3_res"].iloc[0])
        gdf = gdf.drop(columns=["kind", "h3_res"])
        return cls(kind=kind, gdf=gdf, h3_res=None if res < 0 else res)


def _finish(gdf: gpd.GeoDataFrame) -> gpd.GeoDataFrame:
    utm = gdf.estimate_utm_crs()
    projected = gdf.to_crs(utm)
    gdf = gdf.copy()
    gdf["area_km2"] = projected.geometry.area.to_numpy() / 1e6
    cent = projected.geometry.centroid.to_crs("EPSG:4326")
    gdf["lat"] = cent.y.to_numpy()
    gdf["lon"] = cent.x.to_numpy()
    return gdf[["zone_id", "area_km2", "lat", "lon", "geometry"]]


def h3_zones_for_points(lon: np.ndarray, lat: np.ndarray, *, res: int = DEFAULT_H3_RES) -> Zones:
    """H3 cells that contain at least one of the points (e.g. road samples of a net)."""
    cells = sorted(
        {h3.latlng_to_cell(float(la), float(lo), res) for lo, la in zip(lon, lat, strict=True)}
    )
    if not cells:
        msg = "no points to cover with H3 cells"
        raise ZoneError(msg)
    geoms = [shapely.Polygon([(lo, la) for la, lo in h3.cell_to_boundary(c)]) for c in cells]
    gdf = gpd.GeoDataFrame({"zone_id": cells}, geometry=geoms, crs="EPSG:4326")
    return Zones(kind="h3", gdf=_finish(gdf), h3_res=res)


def h3_zones_for_net(
    net: NetGeometry, *, res: int = DEFAULT_H3_RES, spacing_m: float = 10.0
) -> Zones:
    """H3 cells over a scenario's network: every cell a drivable edge passes through.

    So every zone holds road (its risk can go onto edges) and every road
    piece lies in a zone.
    """
    s = sample_edges(net, spacing_m=spacing_m)
    lon, lat = net.xy_to_lonlat(s.x, s.y)
    return h3_zones_for_points(lon, lat, res=res)


def admin_zones(city: str, level: str, *, data_dir: str | Path) -> Zones:
    """Administrative polygons from the shared boundary files (zone_id = their own label)."""
    layers = ADMIN_LAYERS.get(city)
    if layers is None or level not in layers:
        known = ", ".join(f"{c}:{lv}" for c, lvs in ADMIN_LAYERS.items() for lv in lvs)
        msg = f"no admin zone layer {city}:{level}; known layers: {known}"
        raise ZoneError(msg)
    rel, prop = layers[level]
    path = Path(data_dir) / rel
    if not path.is_file():
        msg = f"{path}: boundary file for {city} {level} zones not found (pass --data-dir)"
        raise ZoneError(msg)
    gdf = gpd.read_file(path).to_crs("EPSG:4326")
    if prop not in gdf.columns:
        msg = f"{path}: property {prop!r} missing; columns are {list(gdf.columns)}"
        raise ZoneError(msg)
    gdf = gdf[gdf[prop].notna()].copy()
    if city == "seattle" and level == "beat":
        gdf = gdf[gdf[prop].astype(str) != OUTSIDE_BEAT]  # outside the city / water
    label = gdf[prop]
    if pd.api.types.is_float_dtype(label):
        label = label.astype("int64")
    gdf["zone_id"] = label.astype(str).str.strip()
    gdf = gdf.dissolve(by="zone_id", as_index=False)  # multi-part units become one zone
    gdf["geometry"] = shapely.make_valid(gdf.geometry.to_numpy())
    return Zones(kind=level, gdf=_finish(gdf.sort_values("zone_id").reset_index(drop=True)))


def h3_zones_for_polygon(polygon: Any, *, res: int = DEFAULT_H3_RES) -> Zones:
    """H3 cells that overlap a WGS84 (multi)polygon, e.g. a city outline (no point is left out)."""
    shape = h3.geo_to_h3shape(shapely.geometry.mapping(polygon))
    cells = sorted(h3.h3shape_to_cells_experimental(shape, res, contain="overlap"))
    if not cells:
        msg = f"the polygon holds no H3 cell centre at resolution {res}: use a finer one"
        raise ZoneError(msg)
    geoms = [shapely.Polygon([(lo, la) for la, lo in h3.cell_to_boundary(c)]) for c in cells]
    gdf = gpd.GeoDataFrame({"zone_id": cells}, geometry=geoms, crs="EPSG:4326")
    return Zones(kind="h3", gdf=_finish(gdf), h3_res=res)


CITY_OUTLINES = {
    "dc": "dc/boundaries/dc_boundary.geojson",
    "seattle": "seattle/boundaries/seattle_police_beats_2018-present.geojson",
}


def city_outline(city: str, *, data_dir: str | Path) -> Any:
    """The city's outline (WGS84 polygon): DC's boundary; Seattle's beats dissolved (no 99)."""
    rel = CITY_OUTLINES.get(city)
    if rel is None:
        msg = f"no outline for city {city!r}; known: {sorted(CITY_OUTLINES)}"
        raise ZoneError(msg)
    path = Path(data_dir) / rel
    if not path.is_file():
        msg = f"{path}: outline file for {city} not found (pass --data-dir)"
        raise ZoneError(msg)
    gdf = gpd.read_file(path).to_crs("EPSG:4326")
    if city == "seattle":
        gdf = gdf[gdf["beat"].astype(str) != OUTSIDE_BEAT]
    return shapely.make_valid(shapely.union_all(gdf.geometry.to_numpy()))
