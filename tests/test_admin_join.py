"""The spatial join's lookup grid decides exactly what the point-in-polygon test decides."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from forecasting.incidents.admin_join import EXACT, FAR, PolygonLayer, UniquePoints

CRS = "EPSG:32618"  # UTM 18N, metres


def _units_file(tmp_path: Path) -> Path:
    """Four wavy units tiling a square, one with a hole, and an island apart, as GeoJSON."""
    import pyproj

    rng = np.random.default_rng(3)
    t = np.linspace(0, 4000, 200)
    wave = 4000 / 2 + 150 * np.sin(t / 300) + rng.normal(0, 3, len(t))
    left = shapely.Polygon([(0, 0), *zip(wave, t, strict=True), (0, 4000)])
    right = shapely.Polygon([(4000, 0), *zip(wave, t, strict=True), (4000, 4000)])
    cut = shapely.box(-1, 2000, 4001, 4001)
    units = [
        left.difference(cut),
        left.intersection(cut).difference(shapely.Point(800, 3000).buffer(300)),
        right.difference(cut),
        right.intersection(cut),
        shapely.Point(6000, 6000).buffer(400),
    ]
    to_wgs = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    feats = []
    for i, g in enumerate(units):
        g = shapely.transform(g.buffer(0), lambda xy: np.column_stack(to_wgs.transform(*xy.T)))
        feats.append(
            {
                "type": "Feature",
                "properties": {"UNIT": f"U{i}"},
                "geometry": json.loads(shapely.to_geojson(g)),
            }
        )
    path = tmp_path / "units.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


@pytest.fixture(scope="module")
def layer(tmp_path_factory: pytest.TempPathFactory) -> PolygonLayer:
    path = _units_file(tmp_path_factory.mktemp("units"))
    return PolygonLayer.from_file(path, "UNIT", crs=CRS, cache=False, tie_m=5.0, snap_m=50.0)


def _points(layer: PolygonLayer, n: int = 40_000) -> tuple[np.ndarray, np.ndarray]:
    """Uniform points over and around the layer, points on and just beside boundary vertices."""
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = shapely.total_bounds(layer.geoms)
    x = rng.uniform(x0 - 500, x1 + 1000, n)
    y = rng.uniform(y0 - 500, y1 + 1000, n)
    v = shapely.get_coordinates(shapely.boundary(layer.geoms))
    v = v[rng.choice(len(v), min(len(v), 20_000), replace=False)]
    near = np.repeat(v, 2, axis=0) + rng.normal(0, 20, (len(v) * 2, 2))
    xs = np.concatenate([x, v[:, 0], near[:, 0], [np.nan, 1e7]])
    ys = np.concatenate([y, v[:, 1], near[:, 1], [np.nan, -1e7]])
    return xs, ys


def _rows_at(x: np.ndarray, y: np.ndarray) -> UniquePoints:
    """Every point once, and a fifth of them again as further rows (crime repeats at a place)."""
    extra = np.random.default_rng(5).integers(0, len(x), len(x) // 5)
    return UniquePoints(x, y, np.concatenate([np.arange(len(x)), extra]))


def test_grid_classifies_most_cells(layer: PolygonLayer) -> None:
    grid = layer._grid
    assert grid is not None
    share = {k: float(np.mean(grid.value == k)) for k in (EXACT, FAR)}
    assert 0 < share[EXACT] < 0.5  # the band along boundaries only
    assert share[FAR] > 0.05  # the corner away from every unit
    assert set(np.unique(grid.value[grid.value >= 0])) == {0, 1, 2, 3, 4}


def test_grid_join_equals_exact_join(layer: PolygonLayer) -> None:
    x, y = _points(layer)
    pts = _rows_at(x, y)
    rng = np.random.default_rng(1)
    n = len(pts.inverse)
    hint = np.where(rng.random(n) < 0.5, rng.choice(layer.labels, n), None)
    with_grid, st_grid = layer.assign(pts, hint=list(hint))
    grid, layer._grid = layer._grid, None
    try:
        exact, st_exact = layer.assign(pts, hint=list(hint))
    finally:
        layer._grid = grid
    assert np.array_equal(with_grid, exact)
    assert st_grid.as_dict() == st_exact.as_dict()
    # The sample reaches every outcome: inside, tie broken by the hint, snapped, unassigned.
    assert st_exact.ambiguous > 100 and st_exact.tie_by_source > 10
    assert st_exact.snapped > 100 and st_exact.unassigned > 100


def test_grid_survives_the_disk_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, layer: PolygonLayer
) -> None:
    monkeypatch.setenv("PATROL_CACHE_DIR", str(tmp_path / "cache"))
    path = _units_file(tmp_path)
    built = PolygonLayer.from_file(path, "UNIT", crs=CRS)
    loaded = PolygonLayer.from_file(path, "UNIT", crs=CRS)
    assert built._grid is not None and loaded._grid is not None
    assert np.array_equal(built._grid.value, loaded._grid.value)
    x, y = _points(layer)
    pts = _rows_at(x, y)
    assert np.array_equal(built.assign(pts)[0], loaded.assign(pts)[0])


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("rel", "label", "exclude"),
    [
        ("dc/boundaries/dc_census_block_groups_2010.geojson", "GEOID", ()),
        ("seattle/boundaries/seattle_police_beats_2018-present.geojson", "beat", ("99",)),
    ],
)
def test_grid_equals_exact_on_real_boundaries(
    data: Path, rel: str, label: str, exclude: tuple[str, ...]
) -> None:
    """Real layers (coastlines, hundreds of units) and points all over and around them."""
    import geopandas as gpd

    from forecasting.incidents.admin_join import utm_crs

    path = data / rel
    c = gpd.read_file(path).to_crs(4326).union_all().centroid
    real = PolygonLayer.from_file(
        path, label, crs=utm_crs(c.x, c.y), exclude=exclude, cache=False, snap_m=100.0
    )
    x, y = _points(real, 30_000)
    pts = _rows_at(x, y)
    with_grid, st_grid = real.assign(pts)
    grid, real._grid = real._grid, None
    try:
        exact, st_exact = real.assign(pts)
    finally:
        real._grid = grid
    assert np.array_equal(with_grid, exact)
    assert st_grid.as_dict() == st_exact.as_dict()
    assert grid is not None and np.mean(grid.value >= 0) > 0.3  # most cells decided by lookup
