"""Administrative units by spatial join: which ward / PSA / beat / MCPP a point lies in.

Incident coordinates are block centroids placed on street centrelines, and
streets are where ward and beat boundaries run, so many points sit within a
metre of two units. The join is therefore: the unit that contains the point;
where the point lies within ``tie_m`` of more than one unit the join is
ambiguous and the row's own field breaks the tie when it names one of the
candidates (else the containing unit); a point outside every unit but within
``snap_m`` of one takes the nearest. Points are joined once per distinct
coordinate (crime repeats at exactly the same block centroids). A grid over
the layer answers most points by one array lookup: a cell farther than
``tie_m`` from every boundary lies inside one unit, one farther than ``snap_m``
outside all lies outside; only points in the cells along boundaries are tested
exactly, against polygons cut into tiles so that each test is cheap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyproj
import shapely


class BoundaryFileError(ValueError):
    """A boundary file is missing, unreadable or lacks the label field."""


@dataclass
class JoinStats:
    """How a layer's join went, for the ingest summary."""

    rows: int = 0
    contained: int = 0
    ambiguous: int = 0  # near several units (tie broken by the row's field or containment)
    tie_by_source: int = 0  # of those, decided by the row's own field
    snapped: int = 0  # outside every unit, nearest within snap_m
    unassigned: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class PolygonLayer:
    """Labelled polygons in a metric CRS, tiled and indexed for fast point joins."""

    name: str
    labels: np.ndarray  # object array of str, one per polygon
    geoms: np.ndarray  # shapely polygons in ``crs``
    crs: str
    tie_m: float = 5.0
    snap_m: float = 50.0
    max_vertices: int = 256  # tiles are cut until they have at most this many vertices
    attrs: dict[str, np.ndarray] = field(default_factory=dict)  # other properties per polygon
    _tiles: shapely.STRtree | None = field(default=None, repr=False)
    _tile_owner: np.ndarray | None = field(default=None, repr=False)
    _segs: shapely.STRtree | None = field(default=None, repr=False)
    _seg_owner: np.ndarray | None = field(default=None, repr=False)
    _poly_tree: shapely.STRtree | None = field(default=None, repr=False)
    _grid: CellGrid | None = field(default=None, repr=False)

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        label_field: str | None,
        *,
        crs: str,
        name: str | None = None,
        exclude: tuple[str, ...] = (),
        keep: tuple[str, ...] = (),
        tie_m: float = 5.0,
        snap_m: float = 50.0,
        dissolve: str | None = None,
        cache: bool = True,
    ) -> PolygonLayer:
        """Read a polygon GeoJSON/GPKG; ``label_field`` names each unit; ``exclude`` drops labels.

        ``dissolve``: merge all polygons into one unit of that label (a city's
        outline for the out-of-area check). The built index (tiles, boundary
        runs, lookup grid) is cached on disk, keyed by the file's sha256 and
        these options (``cache_dir()``), so later runs skip parsing the GeoJSON,
        cutting the polygons and classifying the grid.
        """
        path = Path(path)
        key = None
        if cache and path.is_file():
            options = (label_field, crs, exclude, keep, tie_m, snap_m, dissolve)
            key = _cache_key(path, options)
            hit = _load_cached(key, name or path.stem, crs, tie_m=tie_m, snap_m=snap_m)
            if hit is not None:
                return hit
        try:
            gdf = read_polygons(path)
        except (OSError, ValueError) as exc:
            msg = f"{path}: cannot read boundary file ({exc}); check the path or re-download it"
            raise BoundaryFileError(msg) from exc
        fields = [*([label_field] if label_field else []), *keep]
        missing = [c for c in fields if c not in gdf.columns]
        if missing:
            msg = (
                f"{path}: boundary file has no field(s) {missing} "
                f"(fields: {sorted(c for c in gdf.columns if c != 'geometry')})"
            )
            raise BoundaryFileError(msg)
        labels = gdf[label_field].map(_label_str) if label_field else pd.Series("", gdf.index)
        ok = labels.notna() & ~labels.isin(list(exclude)) & gdf.geometry.notna()
        gdf, labels = gdf[ok], labels[ok]
        geoms = np.asarray(gdf.geometry.to_crs(crs).make_valid().values, dtype=object)
        attrs = {k: gdf[k].map(_label_str).to_numpy(dtype=object) for k in keep}
        label_arr = labels.to_numpy(dtype=object)
        if dissolve is not None:
            geoms = np.asarray([shapely.union_all(geoms)], dtype=object)
            label_arr = np.asarray([dissolve], dtype=object)
            attrs = {}
        layer = cls(
            name or path.stem, label_arr, geoms, crs, tie_m=tie_m, snap_m=snap_m, attrs=attrs
        )
        layer._build()
        if key is not None:
            _store_cached(key, layer)
        return layer

    def _build(self, prebuilt: dict[str, Any] | None = None) -> None:
        if prebuilt is not None:  # from the disk cache
            self._tiles = shapely.STRtree(prebuilt["tiles"])
            self._tile_owner = prebuilt["tile_owner"]
            self._segs = shapely.STRtree(prebuilt["segs"])
            self._seg_owner = prebuilt["seg_owner"]
            self._poly_tree = shapely.STRtree(self.geoms)
            self._grid = prebuilt["grid"]
            return
        tiles, owners = [], []
        for i, g in enumerate(self.geoms):
            parts = _subdivide(g, self.max_vertices)
            tiles.extend(parts)
            owners.extend([i] * len(parts))
        self._tiles = shapely.STRtree(np.asarray(tiles, dtype=object))
        self._tile_owner = np.asarray(owners, dtype=np.int64)
        # Boundary pieces (runs of up to 16 vertices): a point near a piece is near its unit.
        rings, ring_owner = shapely.get_parts(shapely.boundary(self.geoms), return_index=True)
        pieces, owner = [], []
        for ring, own in zip(rings, ring_owner, strict=True):
            c = shapely.get_coordinates(ring)
            for start in range(0, max(len(c) - 1, 1), 15):
                chunk = c[start : start + 16]
                if len(chunk) >= 2:
                    pieces.append(chunk)
                    owner.append(own)
        lens = np.array([len(p) for p in pieces])
        lines = shapely.linestrings(
            np.concatenate(pieces), indices=np.repeat(np.arange(len(lens)), lens)
        )
        self._segs = shapely.STRtree(lines)
        self._seg_owner = np.asarray(owner, dtype=np.int64)
        self._poly_tree = shapely.STRtree(self.geoms)
        self._grid = self._classify_grid()

    def _classify_grid(self) -> CellGrid:
        """Each cell: the one unit it lies in, FAR (outside all, beyond snap_m) or EXACT.

        A cell inside a unit and farther than ``tie_m`` from every boundary can
        hold only points that the exact test gives to that unit with no tie; a
        cell outside every unit and farther than ``snap_m`` from every boundary
        only points that stay unassigned. Every other cell is left to the test.
        Cells near a boundary are marked by rasterising the boundary (in pieces
        shorter than a cell, each marking the cells its box, grown by the
        distance, touches: more than needed, never fewer); the cells left form
        regions that no boundary crosses, so one point tested per region tells
        the unit of all its cells.
        """
        from scipy import ndimage

        assert self._tiles is not None and self._tile_owner is not None
        x0, y0, x1, y1 = shapely.total_bounds(self.geoms)
        cell = max(GRID_MIN_CELL_M, float(np.sqrt((x1 - x0) * (y1 - y0) / GRID_CELLS)))
        nx, ny = int((x1 - x0) // cell) + 1, int((y1 - y0) // cell) + 1
        grid = CellGrid(float(x0), float(y0), cell, nx, ny, np.full(nx * ny, EXACT, np.int32))
        pieces = _boundary_pieces(self.geoms, cell)
        near_tie = grid.touched(pieces, self.tie_m)
        regions, n_regions = ndimage.label(~near_tie.reshape(ny, nx))  # 4-connected
        regions = regions.ravel()
        # One cell per region: how many units hold its centre (overlaps: left to the test).
        labels, first = np.unique(regions, return_index=True)
        first, labels = first[labels > 0], labels[labels > 0]
        cx = x0 + (first % nx + 0.5) * cell
        cy = y0 + (first // nx + 0.5) * cell
        ip, it = self._tiles.query(shapely.points(cx, cy), predicate="intersects")
        m = len(self.geoms)
        key = np.unique(ip * m + self._tile_owner[it])
        n_units = np.bincount(labels[key // m], minlength=n_regions + 1)
        unit = np.full(n_regions + 1, -1, dtype=np.int64)
        unit[labels[key // m]] = key % m
        inside = (regions > 0) & (n_units[regions] == 1)
        grid.value[inside] = unit[regions[inside]]
        outside = (regions > 0) & (n_units[regions] == 0)
        if self.snap_m > self.tie_m:
            outside &= ~grid.touched(pieces, self.snap_m)
        grid.value[outside] = FAR
        return grid

    def assign(self, points: UniquePoints, *, hint: Any = None) -> tuple[np.ndarray, JoinStats]:
        """Polygon index per row (-1 where none) and the join statistics.

        ``points``: the rows' distinct points in the layer's CRS (``project_distinct``);
        ``hint``: the row's own label per row (str or None), to break ties.
        """
        n = len(points.inverse)
        stats = JoinStats(rows=n)
        if n == 0:
            return np.full(0, -1, dtype=np.int64), stats
        inverse, n_pts = points.inverse, len(points.x)
        assert self._tiles is not None and self._segs is not None and self._poly_tree is not None
        assert self._tile_owner is not None and self._seg_owner is not None
        # The grid decides most points; the rest (``todo``) are tested exactly, but for
        # points without finite coordinates, which lie in no unit (GEOS refuses them).
        grid = (
            self._grid.lookup(points.x, points.y)
            if self._grid is not None
            else np.full(n_pts, EXACT, dtype=np.int32)
        )
        finite = np.isfinite(points.x) & np.isfinite(points.y)
        todo = np.flatnonzero((grid == EXACT) & finite)
        pts = shapely.points(points.x[todo], points.y[todo])
        ip, it = self._tiles.query(pts, predicate="intersects")
        contain = np.where(grid >= 0, grid, -1).astype(np.int64)
        contain[todo[ip]] = self._tile_owner[it]  # last wins where units overlap; see ties
        sp, sg = self._segs.query(pts, predicate="dwithin", distance=self.tie_m)
        m = len(self.geoms)
        key = np.concatenate(
            [todo[ip] * m + self._tile_owner[it], todo[sp] * m + self._seg_owner[sg]]
        )
        key = np.unique(key)  # 1-D: sorted by point, then unit
        pairs = np.column_stack([key // m, key % m])
        n_cand = np.bincount(pairs[:, 0], minlength=n_pts) + (grid >= 0)
        # Unambiguous: one candidate unit.
        first = np.where(grid >= 0, grid, -1).astype(np.int64)
        first[pairs[::-1, 0]] = pairs[::-1, 1]
        u_choice = np.where(n_cand == 1, first, -1)
        # Outside every unit (and not known to be far): nearest within snap_m.
        none_t = np.flatnonzero(n_cand[todo] == 0)
        snapped = np.zeros(n_pts, dtype=bool)
        if len(none_t) and self.snap_m > 0:
            qi, qg = self._poly_tree.query_nearest(
                pts[none_t], max_distance=self.snap_m, all_matches=False
            )
            u_choice[todo[none_t[qi]]] = qg
            snapped[todo[none_t[qi]]] = True
        row_choice = u_choice[inverse]
        # Ambiguous points: decided per row (the row's own field may break the tie).
        is_amb = n_cand > 1
        per_point = np.bincount(inverse, minlength=n_pts)  # rows at each point
        if is_amb.any():
            amb_u = np.flatnonzero(is_amb)
            amb_pairs = pairs[is_amb[pairs[:, 0]]]
            fallback = contain.copy()
            at = np.full(n_pts, -1, dtype=np.int64)
            at[todo] = np.arange(len(todo))
            for u in amb_u[contain[amb_u] < 0]:  # near units but inside none: rare
                fallback[u] = self._nearest(pts[at[u]], list(amb_pairs[amb_pairs[:, 0] == u, 1]))
            amb_rows = np.flatnonzero(is_amb[inverse])
            row_choice[amb_rows] = fallback[inverse[amb_rows]]
            if hint is not None:
                r, g = self._match_hints(_as_arrow(hint), amb_rows, inverse[amb_rows], amb_pairs)
                stats.tie_by_source = int((row_choice[r] != g).sum())
                row_choice[r] = g
            stats.ambiguous = int(per_point[is_amb].sum())
        stats.snapped = int(per_point[snapped].sum())
        stats.contained = int(per_point[contain >= 0].sum())
        # Ambiguous points always get a unit (the containing or the nearest candidate).
        stats.unassigned = int(per_point[(u_choice < 0) & ~is_amb].sum())
        return row_choice, stats

    def _match_hints(
        self, hint: pa.Array, rows: np.ndarray, row_u: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rows whose own label names one of their point's candidate units: (rows, unit)."""
        ulabels, poly_code = np.unique(self.labels.astype(str), return_inverse=True)
        n_lab = len(ulabels)
        value_set = pa.array(ulabels.tolist(), pa.string())
        if isinstance(hint, pa.DictionaryArray):  # look up each distinct label once
            per_value = pc.index_in(hint.dictionary.cast(pa.string()), value_set=value_set)
            per_value = pc.fill_null(per_value, -1).to_numpy(zero_copy_only=False)
            ind = pc.fill_null(hint.indices.take(pa.array(rows)), -1).to_numpy(zero_copy_only=False)
            code = np.where(ind >= 0, np.append(per_value, -1)[ind], -1).astype(np.int64)
        else:
            code = pc.index_in(hint.take(pa.array(rows)), value_set=value_set)
            code = pc.fill_null(code, -1).to_numpy(zero_copy_only=False).astype(np.int64)
        pkey = pairs[:, 0] * n_lab + poly_code[pairs[:, 1]]
        order = np.argsort(pkey, kind="stable")
        sorted_keys = pkey[order]
        rkey = row_u * n_lab + code
        at = np.minimum(np.searchsorted(sorted_keys, rkey), len(sorted_keys) - 1)
        ok = (code >= 0) & (sorted_keys[at] == rkey)
        return rows[ok], pairs[order[at[ok]], 1]

    def _nearest(self, pt: shapely.Point, cands: list[int]) -> int:
        d = shapely.distance(pt, self.geoms[cands])
        return cands[int(np.argmin(d))]

    def label_of(self, idx: np.ndarray, attr: str | None = None) -> pa.Array:
        """Label (or another kept property) per index, as an arrow string array; null for -1."""
        values = self.labels if attr is None else self.attrs[attr]
        table = pa.array(list(values), pa.string(), from_pandas=True)
        return table.take(pa.array(idx, mask=idx < 0))


@dataclass
class UniquePoints:
    """The distinct points of a coordinate array (joins run once per distinct point)."""

    x: np.ndarray  # coordinates of the distinct points (a layer's CRS)
    y: np.ndarray
    inverse: np.ndarray  # row -> index into x / y

    def rows(self, rows: np.ndarray) -> UniquePoints:
        """The same distinct points for a subset of the rows."""
        return UniquePoints(self.x, self.y, self.inverse[rows])


def project_distinct(lon: np.ndarray, lat: np.ndarray, crs: str) -> UniquePoints:
    """Project each distinct lon/lat once (block centroids repeat): the distinct points in ``crs``."""
    if len(lon) == 0:
        return UniquePoints(lon.copy(), lat.copy(), np.zeros(0, dtype=np.int64))
    key = lon.view(np.uint64) * np.uint64(0x9E3779B97F4A7C15) ^ lat.view(np.uint64)
    codes, first = _first_index(key)
    # A hash collision would pair different points: such rows get a point of their own.
    bad = np.flatnonzero((lon[first][codes] != lon) | (lat[first][codes] != lat))
    if len(bad):
        codes[bad] = len(first) + np.arange(len(bad))
        first = np.concatenate([first, bad])
    ux, uy = project(lon[first], lat[first], crs)
    return UniquePoints(ux, uy, codes)


GRID_CELLS = 250_000  # cells of a layer's lookup grid (bigger cells for bigger areas)
GRID_MIN_CELL_M = 20.0
FAR = -1  # grid value: outside every unit and farther than snap_m from all
EXACT = -2  # grid value: near a boundary, test the point exactly


@dataclass
class CellGrid:
    """A square grid over a layer; ``value`` per cell: a unit index, FAR or EXACT."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    value: np.ndarray  # int32, row-major (ny, nx)

    def touched(self, pieces: np.ndarray, dist: float) -> np.ndarray:
        """Cells whose box any piece's box, grown by ``dist`` (and 1 mm), touches."""
        grow = dist + 1e-3
        lo_x = np.minimum(pieces[:, 0], pieces[:, 2]) - grow
        hi_x = np.maximum(pieces[:, 0], pieces[:, 2]) + grow
        lo_y = np.minimum(pieces[:, 1], pieces[:, 3]) - grow
        hi_y = np.maximum(pieces[:, 1], pieces[:, 3]) + grow
        i0 = np.clip(np.floor((lo_x - self.x0) / self.cell), 0, self.nx - 1).astype(np.int64)
        i1 = np.clip(np.floor((hi_x - self.x0) / self.cell), 0, self.nx - 1).astype(np.int64)
        j0 = np.clip(np.floor((lo_y - self.y0) / self.cell), 0, self.ny - 1).astype(np.int64)
        j1 = np.clip(np.floor((hi_y - self.y0) / self.cell), 0, self.ny - 1).astype(np.int64)
        w, h = i1 - i0 + 1, j1 - j0 + 1
        count = w * h
        piece = np.repeat(np.arange(len(pieces)), count)
        k = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        i = i0[piece] + k % w[piece]
        j = j0[piece] + k // w[piece]
        mask = np.zeros(self.nx * self.ny, dtype=bool)
        mask[j * self.nx + i] = True
        return mask

    def lookup(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The cell value per point; EXACT off the grid (or NaN)."""
        with np.errstate(invalid="ignore"):
            i = np.floor((x - self.x0) / self.cell)
            j = np.floor((y - self.y0) / self.cell)
            on = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
        out = np.full(len(x), EXACT, dtype=np.int32)
        out[on] = self.value[j[on].astype(np.int64) * self.nx + i[on].astype(np.int64)]
        return out


def _first_index(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    codes, uniques = pd.factorize(key)
    first = np.full(len(uniques), -1, dtype=np.int64)
    first[codes[::-1]] = np.arange(len(codes) - 1, -1, -1)
    return codes.astype(np.int64), first


CACHE_VERSION = "2"


def cache_dir() -> Path:
    """Where built boundary indexes are kept: ``$PATROL_CACHE_DIR`` or ~/.cache/patrol-testbed."""
    import os

    root = os.environ.get("PATROL_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "patrol-testbed" / "boundaries"


def _cache_key(path: Path, options: tuple) -> str:
    import hashlib

    h = hashlib.sha256(path.read_bytes())
    h.update(repr((CACHE_VERSION, options, 256, 16, GRID_CELLS, GRID_MIN_CELL_M)).encode())
    return h.hexdigest()[:32]


def _store_cached(key: str, layer: PolygonLayer) -> None:
    """Write the built index (best effort: a read-only home just means no cache)."""
    import pyarrow.parquet as pq

    assert layer._tiles is not None and layer._segs is not None
    assert layer._tile_owner is not None and layer._seg_owner is not None
    kinds = (
        [("poly", i, g) for i, g in enumerate(layer.geoms)]
        + [
            ("tile", int(o), g)
            for o, g in zip(layer._tile_owner, layer._tiles.geometries, strict=True)
        ]
        + [
            ("seg", int(o), g)
            for o, g in zip(layer._seg_owner, layer._segs.geometries, strict=True)
        ]
    )
    table = pa.table(
        {
            "kind": [k for k, _, _ in kinds],
            "owner": pa.array([o for _, o, _ in kinds], pa.int64()),
            "wkb": pa.array(list(shapely.to_wkb([g for _, _, g in kinds])), pa.binary()),
        }
    )
    g = layer._grid
    assert g is not None
    meta = {
        "labels": list(layer.labels),
        "attrs": {k: list(v) for k, v in layer.attrs.items()},
        "grid": {"x0": g.x0, "y0": g.y0, "cell": g.cell, "nx": g.nx, "ny": g.ny},
    }
    grid_row = pa.table(
        {
            "kind": ["grid"],
            "owner": pa.array([-1], pa.int64()),
            "wkb": pa.array([g.value.astype("<i4").tobytes()], pa.binary()),
        }
    )
    table = pa.concat_tables([table, grid_row])
    table = table.replace_schema_metadata({"patrol.layer": _json_dumps(meta)})
    try:
        out = cache_dir() / f"{key}.parquet"
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_suffix(".part")
        pq.write_table(table, part)
        part.replace(out)
    except OSError:
        return


def _load_cached(
    key: str, name: str, crs: str, *, tie_m: float, snap_m: float
) -> PolygonLayer | None:
    import json

    import pyarrow.parquet as pq

    path = cache_dir() / f"{key}.parquet"
    if not path.is_file():
        return None
    try:
        table = pq.read_table(path)
        meta = json.loads(table.schema.metadata[b"patrol.layer"])
    except (OSError, KeyError, ValueError, pa.ArrowException):
        return None
    kind = np.asarray(table.column("kind").to_pylist(), dtype=object)
    owner = table.column("owner").to_numpy()
    blobs = table.column("wkb").to_numpy(zero_copy_only=False)
    grid = CellGrid(
        **meta["grid"], value=np.frombuffer(blobs[kind == "grid"][0], dtype="<i4").copy()
    )
    geoms = np.full(len(kind), None, dtype=object)
    geoms[kind != "grid"] = shapely.from_wkb(blobs[kind != "grid"])
    layer = PolygonLayer(
        name,
        np.asarray(meta["labels"], dtype=object),
        geoms[kind == "poly"],
        crs,
        tie_m=tie_m,
        snap_m=snap_m,
        attrs={k: np.asarray(v, dtype=object) for k, v in meta["attrs"].items()},
    )
    layer._build(
        {
            "tiles": geoms[kind == "tile"],
            "tile_owner": owner[kind == "tile"],
            "segs": geoms[kind == "seg"],
            "seg_owner": owner[kind == "seg"],
            "grid": grid,
        }
    )
    return layer


def _json_dumps(obj: Any) -> str:
    import json

    return json.dumps(obj)


def _as_arrow(values: Any) -> pa.Array:
    """A string column (arrow, pandas or numpy) as one arrow string array."""
    if isinstance(values, pa.DictionaryArray):
        return values
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks()
    if isinstance(values, pa.DictionaryArray):
        return values
    if isinstance(values, pa.Array):
        return values.cast(pa.string())
    if isinstance(values, pd.Series):
        return pa.array(values.astype(object).where(values.notna(), None), pa.string())
    return pa.array([None if v is None or v != v else str(v) for v in values], pa.string())


def read_polygons(path: Path):  # -> geopandas.GeoDataFrame
    """Read a polygon file with geopandas (pyogrio); WGS84 assumed when it names no CRS."""
    import geopandas as gpd

    if not path.is_file():
        msg = "no such file"
        raise OSError(msg)
    gdf = gpd.read_file(path)
    if gdf.crs is None:
        gdf = gdf.set_crs("EPSG:4326")
    return gdf


def _boundary_pieces(geoms: np.ndarray, length: float) -> np.ndarray:
    """The polygons' boundary edges cut into pieces no longer than ``length``: (k, 4) x0 y0 x1 y1."""
    rings = shapely.get_parts(shapely.boundary(geoms))
    xy, ring = shapely.get_coordinates(rings, return_index=True)
    same = ring[1:] == ring[:-1]
    a, b = xy[:-1][same], xy[1:][same]
    n = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / length)).astype(np.int64)
    edge = np.repeat(np.arange(len(a)), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    t0 = (k / n[edge])[:, None]
    t1 = ((k + 1) / n[edge])[:, None]
    d = (b - a)[edge]
    return np.hstack([a[edge] + t0 * d, a[edge] + t1 * d])


def _subdivide(geom: shapely.Geometry, max_vertices: int) -> list[shapely.Geometry]:
    """Cut a polygon in halves (longer side first) until each piece is small (ST_Subdivide)."""
    out: list[shapely.Geometry] = []
    stack = [geom]
    while stack:
        g = stack.pop()
        if g.is_empty:
            continue
        if shapely.get_num_coordinates(g) <= max_vertices:
            out.append(g)
            continue
        x0, y0, x1, y1 = g.bounds
        if x1 - x0 >= y1 - y0:
            xm = (x0 + x1) / 2
            halves = [(x0, y0, xm, y1), (xm, y0, x1, y1)]
        else:
            ym = (y0 + y1) / 2
            halves = [(x0, y0, x1, ym), (x0, ym, x1, y1)]
        if max(x1 - x0, y1 - y0) < 1.0:  # degenerate: stop cutting
            out.append(g)
            continue
        stack.extend(shapely.clip_by_rect(g, *h) for h in halves)
    return out


def _label_str(v: object) -> str | None:
    """Polygon labels as strings: 6.0 -> '6', '  A ' -> 'A'."""
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return None
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    s = str(v).strip()
    return s or None


def utm_crs(lon: float, lat: float) -> str:
    """The UTM zone (metres) around a point, for joins where no local CRS is configured."""
    zone = int((lon + 180) // 6) + 1
    return f"EPSG:{(32600 if lat >= 0 else 32700) + zone}"


def project(lon: np.ndarray, lat: np.ndarray, crs: str) -> tuple[np.ndarray, np.ndarray]:
    tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = tr.transform(lon, lat)
    return np.asarray(x), np.asarray(y)


def unproject(x: np.ndarray, y: np.ndarray, crs: str) -> tuple[np.ndarray, np.ndarray]:
    """Metric coordinates in ``crs`` -> lon, lat (WGS84)."""
    tr = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    lon, lat = tr.transform(x, y)
    return np.asarray(lon), np.asarray(lat)
