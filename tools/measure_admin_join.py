"""The admin-join measurement of docs/incidents.md: the lookup grid against plain STRtree joins.

    python tools/measure_admin_join.py [REPEATS]     # Seattle, all yearly files

Each repeat runs, each in a fresh process: a bare ``pyarrow.csv.read_csv`` of the
files, the whole ingest with the grid and its disk cache (warm), and the whole
ingest with the library join in place of the grid (``strtree``: one STRtree over
the whole polygons and one over their whole boundaries; ``strtree_points``: the
STRtree over the points, each polygon queried against it), no tiles, no grid, no
disk cache. The joins give the same table (its hash is printed); the ratios are
per repeat, medians over repeats.
"""

from __future__ import annotations

import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

MODES = ("bare", "grid", "strtree", "strtree_points")


class _PointsTree:
    """The STRtree over the points; each geometry (prepared by GEOS) queried against it."""

    def __init__(self, geoms: np.ndarray) -> None:
        self.geometries = np.asarray(geoms, dtype=object)

    def query(self, pts, predicate=None, distance=None):  # noqa: ANN001, ANN201
        import shapely

        kw = {} if distance is None else {"distance": distance}
        g, p = shapely.STRtree(pts).query(self.geometries, predicate=predicate, **kw)
        order = np.lexsort((g, p))
        return np.vstack([p[order], g[order]])


def _use_library_join(points_tree: bool) -> None:
    import shapely

    from forecasting.incidents import admin_join as aj

    def build(self, prebuilt=None) -> None:  # noqa: ANN001
        tree = _PointsTree if points_tree else shapely.STRtree
        rings, owner = shapely.get_parts(shapely.boundary(self.geoms), return_index=True)
        self._tiles, self._tile_owner = tree(self.geoms), np.arange(len(self.geoms))
        self._segs, self._seg_owner = tree(rings), np.asarray(owner, dtype=np.int64)
        self._poly_tree, self._grid = shapely.STRtree(self.geoms), None

    aj.PolygonLayer._build = build
    aj._load_cached = lambda *a, **k: None
    aj._store_cached = lambda *a, **k: None


def _child(mode: str, data: str, files: list[str]) -> dict:
    if mode == "bare":
        import pyarrow.csv as pacsv

        t0 = time.perf_counter()
        for f in files:
            pacsv.read_csv(f)
        return {"seconds": time.perf_counter() - t0}
    import geopandas  # noqa: F401 - imports are not the ingest's work

    if mode != "grid":
        _use_library_join(points_tree=mode == "strtree_points")
    from forecasting.incidents.ingest import ingest

    t0 = time.perf_counter()
    res = ingest("seattle", files, data_dir=data)
    seconds = time.perf_counter() - t0
    h = hashlib.sha256()
    for col in res.incidents.columns:
        for chunk in col.chunks:
            for buf in chunk.buffers():
                if buf is not None:
                    h.update(buf)
    stages = res.summary["stage_seconds"]
    join_s = stages.get("area", 0) + stages.get("admin_join", 0)
    return {"seconds": seconds, "join_s": join_s, "hash": h.hexdigest()[:16]}


def main() -> None:
    from patrol_io.data_dir import resolve_data_dir

    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    data = resolve_data_dir(required=True)
    assert data is not None
    files = [str(f) for f in sorted((data / "seattle" / "crime").glob("*_data_*.csv.gz"))]
    out: dict[str, list[dict]] = {m: [] for m in MODES}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "PATROL_CACHE_DIR": cache}

        def run(mode: str) -> dict:
            cmd = [sys.executable, __file__, "--child", mode, str(data), *files]
            res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
            return json.loads(res.stdout.strip().splitlines()[-1])

        run("grid")  # builds the boundary cache, as a user's first ingest does
        for _ in range(repeats):
            for mode in MODES:
                out[mode].append(run(mode))
    bare = [r["seconds"] for r in out["bare"]]
    print(f"bare read: median {statistics.median(bare):.3f} s")
    for mode in MODES[1:]:
        ratio = [r["seconds"] / b for r, b in zip(out[mode], bare, strict=True)]
        print(
            f"{mode}: ingest {statistics.median(r['seconds'] for r in out[mode]):.3f} s, "
            f"area + joins {statistics.median(r['join_s'] for r in out[mode]):.3f} s, "
            f"ingest / bare read {statistics.median(ratio):.2f} ({min(ratio):.2f}-{max(ratio):.2f}),"
            f" table {sorted({r['hash'] for r in out[mode]})}"
        )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        print(json.dumps(_child(sys.argv[2], sys.argv[3], sys.argv[4:])))
    else:
        main()
