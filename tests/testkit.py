"""Helpers shared by the tests: CSV files, grid tensors, small hand-made SUMO scenarios.

The crossroads city is a 3 × 3 grid of two-way, one-lane streets (200 m
blocks) with U-turns allowed at every junction, so every junction has at
least two exits and every edge the patrol enters is a decision: a macro step
then covers exactly one edge, entered at ``info["sim_time"]``, which is what
lets a test compute rewards and idleness by hand. Junction ``n{i}_{j}`` is
column i (west → east), row j (south → north); edge ``a-b`` drives a → b.
"""

from __future__ import annotations

import csv
import datetime as dt
import gzip
import io
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pytest
from pyproj import Transformer

from patrol_io.sumo_home import binary, sumo_env
from sumo_nets.common import PatrolType, ScenarioSpec, Station, write_scenario

if TYPE_CHECKING:
    from forecasting.space.tensors import HourlyTensor

TZ = "America/New_York"
LAT0, LON0 = 40.0, -76.0  # farmland in UTM zone 18N, like the synthetic city
BLOCK_M = 200.0
SPEED_MS = 13.89
CENTER = "n1_1"
WEST_IN = "n0_1-n1_1"  # eastbound into the centre: left N, straight E, right S, U-turn W
STATION_EDGE = "n2_1-n2_2"


def need(data: Path, rel: str) -> Path:
    """``data / rel``, or skip the test when the shared data lacks that file."""
    path = data / rel
    if not path.exists():
        pytest.skip(f"{rel} is not in the shared data ({data})")
    return path


def write_rows(
    path: Path, header: Sequence[str], rows: Sequence[Sequence[object]], delimiter: str = ","
) -> Path:
    """A CSV (gzipped when the name ends in .gz), written by the csv module."""
    buf = io.StringIO()
    w = csv.writer(buf, delimiter=delimiter)
    w.writerow(header)
    w.writerows(rows)
    data = buf.getvalue().encode("utf-8")
    path.write_bytes(gzip.compress(data) if path.name.endswith(".gz") else data)
    return path


def _lonlat(i: float, j: float) -> tuple[float, float]:
    to_utm = Transformer.from_crs(4326, 32618, always_xy=True)
    to_geo = Transformer.from_crs(32618, 4326, always_xy=True)
    cx, cy = to_utm.transform(LON0, LAT0)
    return to_geo.transform(cx + (i - 1) * BLOCK_M, cy + (j - 1) * BLOCK_M)


def crossroads_net(folder: Path, *, n: int = 3, split_m: float | None = None) -> Path:
    """The n × n two-way grid as a georeferenced SUMO net (real netconvert).

    ``split_m`` puts two junctions ``split_m`` apart in the middle of the block east
    of the centre: the block becomes ``n1_1-s1``, ``s1-s2`` (short, like the stub
    edges OSM nets have between close junctions) and ``s2-n2_1``, both ways.
    """
    nodes = []
    for i in range(n):
        for j in range(n):
            lon, lat = _lonlat(i, j)
            nodes.append(f'<node id="n{i}_{j}" x="{lon:.8f}" y="{lat:.8f}" type="priority"/>')
    pairs = []
    for i in range(n):
        for j in range(n):
            for a, b in ((i + 1, j), (i, j + 1)):
                if a < n and b < n:
                    pairs.append((f"n{i}_{j}", f"n{a}_{b}"))
    if split_m is not None:
        for name, x in (("s1", 0.5), ("s2", 0.5 + split_m / BLOCK_M)):
            lon, lat = _lonlat(1 + x, 1)
            nodes.append(f'<node id="{name}" x="{lon:.8f}" y="{lat:.8f}" type="priority"/>')
        pairs.remove((CENTER, "n2_1"))
        pairs += [(CENTER, "s1"), ("s1", "s2"), ("s2", "n2_1")]
    edges = [
        f'<edge id="{f}-{t}" from="{f}" to="{t}" numLanes="1" speed="{SPEED_MS}"/>'
        for a, b in pairs
        for f, t in ((a, b), (b, a))
    ]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "x.nod.xml").write_text("<nodes>\n" + "\n".join(nodes) + "\n</nodes>\n")
    (folder / "x.edg.xml").write_text("<edges>\n" + "\n".join(edges) + "\n</edges>\n")
    out = folder / "crossroads.net.xml"
    subprocess.run(
        [binary("netconvert"), "--node-files", str(folder / "x.nod.xml"),
         "--edge-files", str(folder / "x.edg.xml"), "--proj.plain-geo", "true",
         "--proj.utm", "true", "--no-turnarounds.geometry", "false", "--no-warnings", "true",
         "-o", str(out)],
        check=True, capture_output=True, env=sumo_env(),
    )  # fmt: skip
    (folder / "x.nod.xml").unlink()
    (folder / "x.edg.xml").unlink()
    return out


def write_edge_risk(
    folder: Path,
    edges: Sequence[str],
    *,
    start: dt.date,
    end: dt.date,
    risk: Mapping[str, float] | None = None,
    by_hour: bool = False,
    daily: Mapping[str, Sequence[float]] | None = None,
) -> Path:
    """``risk/edge_risk.parquet`` over every local hour from ``start`` to the morning after ``end``.

    ``risk`` gives edges a constant rate (others get 0); ``by_hour`` instead sets
    every edge's risk to the hour's ordinal number since the first hour (UTC), so a
    test can read which hour the env looked up; ``daily`` gives edges 24 rates, one
    per local hour of the day (others get 0), the same every day.
    """
    first = pd.Timestamp(start).tz_localize(TZ)
    last = pd.Timestamp(end + dt.timedelta(days=1)).tz_localize(TZ) + pd.Timedelta(hours=8)
    hours = pd.date_range(first, last, freq="h", inclusive="left")
    ids = list(edges)
    if by_hour:
        values = np.tile(np.arange(len(hours), dtype=float), len(ids))
    elif daily is not None:
        profile = {e: np.asarray(r, dtype=float) for e, r in daily.items()}
        none = np.zeros(24)
        values = np.concatenate([profile.get(e, none)[hours.hour] for e in ids])
    else:
        rates = risk or {}
        values = np.repeat([float(rates.get(e, 0.0)) for e in ids], len(hours))
    df = pd.DataFrame(
        {
            "edge_id": np.repeat(ids, len(hours)),
            "hour_start": hours[np.tile(np.arange(len(hours)), len(ids))],  # stays datetime64
            "risk": values,
        }
    )
    target = folder / "risk" / "edge_risk.parquet"
    target.parent.mkdir(exist_ok=True)
    df.to_parquet(target)
    return target


def crossroads_scenario(
    folder: Path,
    *,
    start: dt.date = dt.date(2024, 10, 1),
    end: dt.date = dt.date(2024, 10, 3),
    risk: Mapping[str, float] | None = None,
    by_hour: bool = False,
    daily: Mapping[str, Sequence[float]] | None = None,
    tank_l: float = 45.0,
    time_to_teleport: float = 300,
    routes_xml: str = "<routes/>\n",
    incidents: str | None = None,
    split_m: float | None = None,
    step_length: float = 1.0,
) -> Path:
    """A complete scenario folder on the crossroads net (patrol type, a station, risk)."""
    net = crossroads_net(folder, split_m=split_m)
    (folder / "bg.rou.xml").write_text(routes_xml)
    import sumolib

    edges = sorted(e.getID() for e in sumolib.net.readNet(str(net)).getEdges())
    spec = ScenarioSpec(
        name="crossroads",
        city="crossroads",
        timezone=TZ,
        net_file=net.name,
        route_files=["bg.rou.xml"],
        start_edges=[WEST_IN],
        stations=[Station(id="fuel_0", lane=f"{STATION_EDGE}_0", start_pos=60.0, end_pos=90.0)],
        date_window=(start, end),
        patrol=PatrolType(tank_l=tank_l),
        risk={"edge_risk": "risk/edge_risk.parquet"},
        incidents=incidents,
        sim={"step_length": step_length, "time_to_teleport": time_to_teleport},
    )
    write_scenario(folder, spec)
    write_edge_risk(folder, edges, start=start, end=end, risk=risk, by_hour=by_hour, daily=daily)
    return folder


def grid_tensor(
    counts: np.ndarray,
    *,
    n_cols: int,
    start: str = "2024-01-01",
    tz: str = "America/New_York",
    spacing_m: float = 500.0,
    lat0: float = 38.9,
    lon0: float = -77.03,
    severity: np.ndarray | None = None,
) -> HourlyTensor:
    """An ``HourlyTensor`` on a square grid of cells (rook adjacency) from ``[T, Z]`` counts.

    Cells are ``spacing_m`` squares laid out row by row from (lat0, lon0); zone
    ids are ``g<row>_<col>``.
    """
    import scipy.sparse as sp

    from forecasting.models.baselines import EARTH_RADIUS_M
    from forecasting.space.tensors import HourlyTensor

    counts = np.asarray(counts, np.float32)
    t, z = counts.shape
    rows = np.arange(z) // n_cols
    cols = np.arange(z) % n_cols
    a = sp.lil_matrix((z, z), dtype=np.float32)
    for i in range(z):
        for j in (i + 1, i + n_cols):
            if j < z and (j == i + n_cols or rows[j] == rows[i]):
                a[i, j] = a[j, i] = 1.0
    dlat = np.degrees(spacing_m / EARTH_RADIUS_M)
    dlon = dlat / np.cos(np.radians(lat0))
    hours = pd.date_range(pd.Timestamp(start, tz=tz), periods=t, freq="h")
    return HourlyTensor(
        zone_ids=[f"g{r}_{c}" for r, c in zip(rows, cols, strict=True)],
        hours=hours,
        counts=counts,
        severity=counts.copy() if severity is None else np.asarray(severity, np.float32),
        adjacency=a.tocsr(),
        zone_area_km2=np.full(z, (spacing_m / 1000.0) ** 2),
        zone_lat=lat0 + rows * dlat,
        zone_lon=lon0 + cols * dlon,
    )


def grid_osm(path: Path, *, lon0: float, lat0: float, n: int = 4, block_m: float = 150.0) -> Path:
    """A tiny OSM XML extract: an n × n grid of two-way residential streets from (lon0, lat0).

    What `patrol nets build-osm` and `patrol city add` read, made in the test, so the
    whole OSM path runs without the shared data.
    """
    dlat = block_m / 111_320.0
    dlon = block_m / (111_320.0 * np.cos(np.radians(lat0)))
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="testkit">']
    node = {}
    for i in range(n):
        for j in range(n):
            node[i, j] = 1 + i * n + j
            lines.append(f'  <node id="{node[i, j]}" version="1" lat="{lat0 + j * dlat:.7f}" '
                         f'lon="{lon0 + i * dlon:.7f}"/>')  # fmt: skip
    way = 1000
    for k in range(n):
        for refs in ([node[k, j] for j in range(n)], [node[i, k] for i in range(n)]):
            way += 1
            nds = "".join(f'<nd ref="{r}"/>' for r in refs)
            lines.append(f'  <way id="{way}" version="1">{nds}<tag k="highway" v="residential"/>'
                         f'<tag k="name" v="Street {way}"/></way>')  # fmt: skip
    lines.append("</osm>")
    path.write_text("\n".join(lines) + "\n")
    return path
