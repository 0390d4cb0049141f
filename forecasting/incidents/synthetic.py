"""A synthetic incident log for the embedded default city, in the DC MPD CSV schema.

Why: ``make run`` must work on a machine with no real data, through the *same*
ingest as DC. Incidents come from a self-exciting (Hawkes) point process,
simulated by its branching (cluster) representation: background events from
an inhomogeneous Poisson process (a few Gaussian hotspots plus a uniform
floor, DC's diurnal and weekly profile), each event triggering
Poisson(branching ratio) offspring with an exponential delay and a small
Gaussian displacement (near-repeat victimisation). Locations are then moved to
the nearest "block point" (edge mid-points of the scenario's net, or a 100 m
lattice), as MPD publishes block centroids. Seeded: same arguments, same file.

The columns are the 25 of DC's "Crime Incidents in YYYY" files, times UTC
(``YYYY/MM/DD HH:MM:SS+00``). XBLOCK/YBLOCK (and X/Y, which equal them in the
2024 file) are the WGS84 points projected with EPSG:26985 (Maryland state
plane) anyway: well defined, though meaningless so far from Maryland. The
administrative columns (WARD … BID) are blank: the synthetic city has none.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyproj
from scipy.spatial import cKDTree

from patrol_io.shifts import SHIFTS, shift_codes

MPD_COLUMNS = [
    "X", "Y", "CCN", "REPORT_DAT", "SHIFT", "METHOD", "OFFENSE", "BLOCK", "XBLOCK", "YBLOCK",
    "WARD", "ANC", "DISTRICT", "PSA", "NEIGHBORHOOD_CLUSTER", "BLOCK_GROUP", "CENSUS_TRACT",
    "VOTING_PRECINCT", "LATITUDE", "LONGITUDE", "BID", "START_DATE", "END_DATE", "OBJECTID",
    "OCTO_RECORD_ID",
]  # fmt: skip

# Offense counts of DC "Crime Incidents in 2024" (29 286 rows), computed once
# from shared/data/dc/crime/dc_crime_incidents_2024.csv.gz.
DC2024_OFFENSE_COUNTS = {
    "THEFT/OTHER": 13010,
    "THEFT F/AUTO": 6680,
    "MOTOR VEHICLE THEFT": 5123,
    "ROBBERY": 2109,
    "ASSAULT W/DANGEROUS WEAPON": 1027,
    "BURGLARY": 1004,
    "HOMICIDE": 187,
    "SEX ABUSE": 142,
    "ARSON": 4,
}
# METHOD (the weapon) by offense, DC 2024 counts: (GUN, KNIFE, OTHERS).
DC2024_METHOD_COUNTS = {
    "THEFT/OTHER": (47, 60, 12903),
    "THEFT F/AUTO": (30, 1, 6649),
    "MOTOR VEHICLE THEFT": (25, 4, 5094),
    "ROBBERY": (1238, 89, 782),
    "ASSAULT W/DANGEROUS WEAPON": (658, 238, 131),
    "BURGLARY": (11, 5, 988),
    "HOMICIDE": (151, 15, 21),
    "SEX ABUSE": (16, 5, 121),
    "ARSON": (0, 0, 4),
}
METHODS = ("GUN", "KNIFE", "OTHERS")
# Share (%) of DC 2024 incidents by local hour of START_DATE (occurrence):
# low at 4-6 a.m., high from noon through the evening.
DC2024_HOUR_PCT = [
    4.03, 2.34, 2.37, 2.03, 1.59, 1.36, 1.63, 2.65, 4.00, 4.49, 5.06, 6.02,
    6.13, 5.64, 5.73, 5.84, 5.70, 5.84, 5.64, 5.11, 4.76, 4.41, 4.06, 3.59,
]  # fmt: skip
# Share (%) by local weekday of START_DATE, Monday first.
DC2024_WEEKDAY_PCT = [15.28, 14.62, 13.61, 13.32, 15.26, 14.01, 13.90]
# Report lag (REPORT_DAT - START_DATE) in DC 2024: median 3.5 h, heavy tail.
REPORT_LAG_MEDIAN_H = 3.5
REPORT_LAG_LOG_SIGMA = 2.0
REPORT_LAG_MAX_H = 24.0 * 60


@dataclass
class SynthParams:
    """Everything that defines a synthetic log (saved beside it)."""

    bbox: tuple[float, float, float, float]  # min_lon, min_lat, max_lon, max_lat
    start: str  # first local date, inclusive
    end: str  # last local date, inclusive
    seed: int = 0
    timezone: str = "America/New_York"
    mean_daily_incidents: float = 16.0  # expected events per day, offspring included
    branching_ratio: float = 0.3  # expected offspring per event (< 1: stationary)
    offspring_delay_mean_h: float = 36.0  # exponential time kernel
    offspring_sigma_m: float = 40.0  # Gaussian space kernel
    n_hotspots: int = 4
    hotspot_sigma_m: tuple[float, float] = (120.0, 300.0)
    hotspot_weight: float = 0.6  # share of background events in hotspots; rest uniform
    repeat_offense_prob: float = 0.5  # an offspring repeats its parent's offense
    block_spacing_m: float = 100.0  # lattice of block points when no net is given
    # Given hotspots instead of random ones: dicts of dx_m, dy_m (from the bbox centre),
    # sigma_m, weight — e.g. a scenario recipe's planted hotspots, so log and risk agree.
    planted_hotspots: list[dict[str, float]] | None = None
    hotspots: list[dict[str, float]] = field(default_factory=list)  # filled when drawn


class SynthParamsError(ValueError):
    """Parameters that cannot make a log (empty bbox, branching ratio >= 1, ...)."""


def _utm_crs(lon: float, lat: float) -> pyproj.CRS:
    zone = int((lon + 180.0) // 6.0) + 1
    return pyproj.CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


def _check(p: SynthParams) -> None:
    problems = []
    x0, y0, x1, y1 = p.bbox
    if not (x0 < x1 and y0 < y1):
        problems.append(f"bbox {p.bbox} is empty: give min_lon,min_lat,max_lon,max_lat")
    if not 0 <= p.branching_ratio < 1:
        problems.append(f"branching_ratio {p.branching_ratio} must be in [0, 1)")
    if p.mean_daily_incidents <= 0:
        problems.append("mean_daily_incidents must be > 0")
    if pd.Timestamp(p.end) < pd.Timestamp(p.start):
        problems.append(f"end {p.end} is before start {p.start}")
    if problems:
        raise SynthParamsError("synthetic incidents: " + "; ".join(problems))


def _lattice(bounds_xy: tuple[float, float, float, float], spacing: float) -> np.ndarray:
    x0, y0, x1, y1 = bounds_xy
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def simulate(
    params: SynthParams,
    *,
    block_points_lonlat: np.ndarray | None = None,
) -> pd.DataFrame:
    """Draw the events: a frame with time_utc, lon, lat, offense, generation, block index."""
    _check(params)
    rng = np.random.default_rng(params.seed)
    x0, y0, x1, y1 = params.bbox
    crs = _utm_crs((x0 + x1) / 2, (y0 + y1) / 2)
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    cx, cy = fwd.transform([x0, x1, x0, x1], [y0, y0, y1, y1])
    bx0, bx1, by0, by1 = min(cx), max(cx), min(cy), max(cy)

    # hotspots: centres away from the edge, a few hundred metres wide
    w, h = bx1 - bx0, by1 - by0
    hx = rng.uniform(bx0 + 0.15 * w, bx1 - 0.15 * w, params.n_hotspots)
    hy = rng.uniform(by0 + 0.15 * h, by1 - 0.15 * h, params.n_hotspots)
    hs = rng.uniform(*params.hotspot_sigma_m, params.n_hotspots)
    hw = rng.dirichlet(np.full(params.n_hotspots, 5.0)) if params.n_hotspots else np.zeros(0)
    if params.planted_hotspots:
        ph = params.planted_hotspots
        params.n_hotspots = len(ph)
        hx = np.array([(bx0 + bx1) / 2 + float(p["dx_m"]) for p in ph])
        hy = np.array([(by0 + by1) / 2 + float(p["dy_m"]) for p in ph])
        hs = np.array([float(p["sigma_m"]) for p in ph])
        hw = np.array([float(p.get("weight", 1.0)) for p in ph])
        hw = hw / hw.sum()
    hlon, hlat = inv.transform(hx, hy)
    params.hotspots = [
        {"lon": float(a), "lat": float(b), "sigma_m": float(s), "weight": float(c)}
        for a, b, s, c in zip(hlon, hlat, hs, hw, strict=True)
    ]

    # background: an inhomogeneous Poisson count per local hour (DST-aware range)
    tz = params.timezone
    first = pd.Timestamp(params.start).tz_localize(tz)
    stop = (pd.Timestamp(params.end) + pd.Timedelta(days=1)).tz_localize(tz)
    hours = pd.date_range(first, stop, freq="h", inclusive="left")
    hour_w = np.array(DC2024_HOUR_PCT) / sum(DC2024_HOUR_PCT) * 24
    wday_w = np.array(DC2024_WEEKDAY_PCT) / sum(DC2024_WEEKDAY_PCT) * 7
    mu = params.mean_daily_incidents * (1 - params.branching_ratio) / 24.0
    rate = mu * hour_w[hours.hour] * wday_w[hours.day_of_week]
    n_per_hour = rng.poisson(rate)
    start_ns = hours.tz_convert("UTC").as_unit("ns").asi8.repeat(n_per_hour)
    t_ns = start_ns + rng.uniform(0, 3600e9, len(start_ns)).astype(np.int64)
    n_bg = len(t_ns)
    in_hot = rng.random(n_bg) < (params.hotspot_weight if params.n_hotspots else 0.0)
    which = rng.choice(max(params.n_hotspots, 1), size=n_bg, p=hw if params.n_hotspots else None)
    ex = (
        np.where(
            in_hot, hx[which] + rng.normal(0, 1, n_bg) * hs[which], rng.uniform(bx0, bx1, n_bg)
        )
        if params.n_hotspots
        else rng.uniform(bx0, bx1, n_bg)
    )
    ey = (
        np.where(
            in_hot, hy[which] + rng.normal(0, 1, n_bg) * hs[which], rng.uniform(by0, by1, n_bg)
        )
        if params.n_hotspots
        else rng.uniform(by0, by1, n_bg)
    )
    offenses = np.array(list(DC2024_OFFENSE_COUNTS))
    mix = np.array(list(DC2024_OFFENSE_COUNTS.values()), float)
    mix /= mix.sum()
    off = rng.choice(len(offenses), size=n_bg, p=mix)

    all_t, all_x, all_y, all_o = [t_ns], [ex], [ey], [off]
    all_g = [np.zeros(n_bg, dtype=np.int64)]
    end_ns = stop.tz_convert("UTC").value
    gen, pt, px, py, po = 0, t_ns, ex, ey, off
    while len(pt):  # offspring, generation by generation (finite: branching ratio < 1)
        gen += 1
        k = rng.poisson(params.branching_ratio, len(pt))
        ct = np.repeat(pt, k) + (
            rng.exponential(params.offspring_delay_mean_h, k.sum()) * 3600e9
        ).astype(np.int64)
        cx_ = np.repeat(px, k) + rng.normal(0, params.offspring_sigma_m, k.sum())
        cy_ = np.repeat(py, k) + rng.normal(0, params.offspring_sigma_m, k.sum())
        same = rng.random(k.sum()) < params.repeat_offense_prob
        co = np.where(same, np.repeat(po, k), rng.choice(len(offenses), size=k.sum(), p=mix))
        keep = ct < end_ns
        pt, px, py, po = ct[keep], cx_[keep], cy_[keep], co[keep]
        all_t.append(pt)
        all_x.append(px)
        all_y.append(py)
        all_o.append(po)
        all_g.append(np.full(len(pt), gen, dtype=np.int64))

    t = np.concatenate(all_t)
    x = np.clip(np.concatenate(all_x), bx0, bx1)
    y = np.clip(np.concatenate(all_y), by0, by1)
    if block_points_lonlat is not None and len(block_points_lonlat):
        bpx, bpy = fwd.transform(block_points_lonlat[:, 0], block_points_lonlat[:, 1])
        blocks = np.column_stack([bpx, bpy])
    else:
        blocks = _lattice((bx0, by0, bx1, by1), params.block_spacing_m)
    _, bidx = cKDTree(blocks).query(np.column_stack([x, y]))
    lon, lat = inv.transform(blocks[bidx, 0], blocks[bidx, 1])
    ev = pd.DataFrame(
        {
            "time_utc": pd.to_datetime(t, unit="ns", utc=True),
            "lon": np.asarray(lon),
            "lat": np.asarray(lat),
            "offense": offenses[np.concatenate(all_o)],
            "generation": np.concatenate(all_g),
            "block": bidx,
        }
    )
    return ev.sort_values("time_utc", kind="stable").reset_index(drop=True)


def _fmt_utc(ts: pd.Series) -> pd.Series:
    return ts.dt.strftime("%Y/%m/%d %H:%M:%S+00")


def to_mpd_rows(events: pd.DataFrame, params: SynthParams) -> pd.DataFrame:
    """The events as rows of DC's 25-column MPD schema (strings, as in the file)."""
    rng = np.random.default_rng(params.seed + 7919)  # its own stream: same events, same rows
    n = len(events)
    start = events["time_utc"]
    lag_h = np.minimum(
        REPORT_LAG_MEDIAN_H * np.exp(rng.normal(0, REPORT_LAG_LOG_SIGMA, n)), REPORT_LAG_MAX_H
    )
    report = start + pd.to_timedelta(np.round(lag_h * 3600), unit="s")
    end = start + pd.to_timedelta(np.round(rng.exponential(3600.0, n)), unit="s")
    local_report_hour = report.dt.tz_convert(params.timezone).dt.hour.to_numpy()
    shift = np.array(list(SHIFTS))[shift_codes(local_report_hour)]
    method = np.empty(n, dtype=object)
    for name, counts in DC2024_METHOD_COUNTS.items():
        m = (events["offense"] == name).to_numpy()
        if m.any():
            p = np.array(counts, float) / sum(counts)
            method[m] = np.array(METHODS)[rng.choice(3, size=int(m.sum()), p=p)]
    sp = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:26985", always_xy=True)
    xb, yb = sp.transform(events["lon"].to_numpy(), events["lat"].to_numpy())
    year2 = start.dt.tz_convert(params.timezone).dt.year.to_numpy() % 100
    seq = pd.Series(year2).groupby(year2).cumcount().to_numpy() + 1
    blk = events["block"].to_numpy()
    lo = (blk % 50) * 100
    block = [
        f"{a} - {a + 99} BLOCK OF SYNTHETIC STREET {b}" for a, b in zip(lo, blk // 50, strict=True)
    ]
    blank = np.full(n, "", dtype=object)
    xs = np.char.mod("%.2f", np.asarray(xb))
    ys = np.char.mod("%.2f", np.asarray(yb))
    rows = pd.DataFrame(
        {
            "X": xs,
            "Y": ys,
            "CCN": [f"{a:02d}{b:06d}" for a, b in zip(year2, seq, strict=True)],
            "REPORT_DAT": _fmt_utc(report).to_numpy(),
            "SHIFT": shift,
            "METHOD": method,
            "OFFENSE": events["offense"].to_numpy(),
            "BLOCK": block,
            "XBLOCK": xs,
            "YBLOCK": ys,
            "WARD": blank,
            "ANC": blank,
            "DISTRICT": blank,
            "PSA": blank,
            "NEIGHBORHOOD_CLUSTER": blank,
            "BLOCK_GROUP": blank,
            "CENSUS_TRACT": blank,
            "VOTING_PRECINCT": blank,
            "LATITUDE": np.char.mod("%.10f", events["lat"].to_numpy()),
            "LONGITUDE": np.char.mod("%.10f", events["lon"].to_numpy()),
            "BID": blank,
            "START_DATE": _fmt_utc(start).to_numpy(),
            "END_DATE": _fmt_utc(end).to_numpy(),
            "OBJECTID": (np.arange(n) + 900000001).astype(str),
            "OCTO_RECORD_ID": blank,
        }
    )
    return rows[MPD_COLUMNS]


def block_points_from_net(net_path: str | Path) -> np.ndarray:
    """Mid-points (lon, lat) of a net's drivable edges, both directions merged."""
    from forecasting.space.net_geometry import read_net

    net = read_net(net_path)
    mx, my = net.edge_midpoints_xy()
    xy = np.unique(np.round(np.column_stack([mx, my]) / 5.0) * 5.0, axis=0)
    lon, lat = net.xy_to_lonlat(xy[:, 0], xy[:, 1])
    return np.column_stack([lon, lat])


def write_synthetic_log(
    out: str | Path,
    params: SynthParams,
    *,
    block_points_lonlat: np.ndarray | None = None,
) -> tuple[Path, pd.DataFrame]:
    """Simulate and write the MPD-schema CSV (gzip if ``.gz``) and ``<stem>.params.json``."""
    import json

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    events = simulate(params, block_points_lonlat=block_points_lonlat)
    rows = to_mpd_rows(events, params)
    rows.to_csv(out, index=False, compression="gzip" if out.suffix == ".gz" else None)
    stem = out.name.removesuffix(".gz").removesuffix(".csv")
    meta = {**asdict(params), "rows": len(rows), "offspring": int((events["generation"] > 0).sum())}
    (out.parent / f"{stem}.params.json").write_text(json.dumps(meta, indent=2))
    return out, rows
