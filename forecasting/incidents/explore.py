"""Exploratory figures and the study-claims table (``patrol data explore``).

Why: before modelling, a researcher looks at when, what and where; and the
study's statements about DC (peak 4-9 p.m., Tuesdays highest, theft over
60 %, its top offenses) are set beside what the data says, computed rather
than assumed. Figures are drawn with matplotlib's object API (no pyplot
state, no display needed). Times are local (the incidents' ``timezone``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyproj
import shapely
from matplotlib.colors import PowerNorm
from matplotlib.figure import Figure
from scipy.ndimage import gaussian_filter

WEEKDAYS = ["Monday", "Tuesday", "Wednesday", "Thursday", "Friday", "Saturday", "Sunday"]
# The study's statements about DC (Majumdar et al. 2025), checked against the data.
STUDY_PEAK_HOURS = (16, 21)  # "4-9 p.m.": local hours 16:00-20:59
STUDY_PEAK_DAY = "Tuesday"
STUDY_THEFT_SHARE = 0.60
# Zones of the zone x hour heatmap per city (admin level), H3 for others.
HEATMAP_LEVEL = {"dc": "neighborhood_cluster", "seattle": "mcpp"}
DEFAULT_INPUTS = {
    "dc": ["dc/crime/dc_crime_incidents_2024.csv.gz"],
    "seattle": ["seattle/crime/seattle_spd_crime_data_2021.csv.gz"],
}
KDE_CELL_M = 50.0
KDE_MAP_BANDWIDTH_M = 150.0


class ExploreError(ValueError):
    """Incidents that cannot be explored (no file, no rows)."""


def load_incidents(
    city: str, *, incidents_parquet: str | Path | None, data_dir: Path | None
) -> pd.DataFrame:
    """The incidents parquet, or the city's default shared file through the ingest."""
    if incidents_parquet is not None:
        return pd.read_parquet(incidents_parquet)
    if city not in DEFAULT_INPUTS or data_dir is None:
        msg = (
            f"explore --city {city}: pass --incidents FILE.parquet (from `patrol data ingest`)"
            + ("" if city not in DEFAULT_INPUTS else " or --data-dir with the shared data")
        )
        raise ExploreError(msg)
    from forecasting.incidents.ingest import ingest

    inputs = [data_dir / p for p in DEFAULT_INPUTS[city]]
    res = ingest(city, inputs, data_dir=data_dir)
    inc = res.incidents
    return inc.to_pandas() if hasattr(inc, "to_pandas") else inc


def _local_times(inc: pd.DataFrame) -> pd.DatetimeIndex:
    tz = str(inc["timezone"].dropna().iloc[0]) if "timezone" in inc else "UTC"
    return pd.DatetimeIndex(pd.to_datetime(inc["time"], utc=True)).tz_convert(tz)


def peak_window(by_hour: np.ndarray, width: int) -> tuple[int, float]:
    """Start hour and share of the busiest ``width`` consecutive hours (wrapping midnight)."""
    total = by_hour.sum()
    sums = np.array([by_hour[(np.arange(width) + s) % 24].sum() for s in range(24)])
    s = int(np.argmax(sums))
    return s, float(sums[s] / total) if total else 0.0


def _hour_label(h: int) -> str:
    h = h % 24
    return f"{(h % 12) or 12} {'a.m.' if h < 12 else 'p.m.'}"


def _time_claims(t: pd.DatetimeIndex, basis: str) -> list[dict[str, Any]]:
    n = len(t)
    by_hour = np.bincount(t.hour, minlength=24).astype(float)
    a, b = STUDY_PEAK_HOURS
    width = b - a
    share_study = by_hour[a:b].sum() / n if n else 0.0
    s, share_best = peak_window(by_hour, width)
    by_day = pd.Series(np.bincount(t.day_of_week, minlength=7), index=WEEKDAYS)
    top_day = str(by_day.idxmax())
    return [
        {
            "claim": f"peak hours ({basis})",
            "study": "4-9 p.m.",
            "data": (
                f"4-9 p.m. holds {share_study:.1%} of incidents (uniform: {width / 24:.1%}); "
                f"busiest {width} h: {_hour_label(s)}-{_hour_label(s + width)} "
                f"({share_best:.1%}, ratio {share_study / max(share_best, 1e-12):.2f}); peak hour {_hour_label(int(np.argmax(by_hour)))}"
            ),
            "value": round(share_study, 4),
            # supported when 4-9 p.m. is (within 5 %) as busy as the busiest 5-hour window
            "verdict": "supported" if share_study >= 0.95 * share_best else "not supported",
        },
        {
            "claim": f"busiest weekday ({basis})",
            "study": "Tuesdays highest",
            "data": f"{top_day} highest ({by_day.max() / n:.1%}); Tuesday {by_day['Tuesday'] / n:.1%}"
            f" (rank {int((by_day > by_day['Tuesday']).sum()) + 1} of 7)",
            "value": top_day,
            "verdict": "supported" if top_day == STUDY_PEAK_DAY else "not supported",
        },
    ]


def claims_table(inc: pd.DataFrame) -> pd.DataFrame:
    """The study's statements beside the data's own figures, with a verdict each.

    Hours and weekdays are computed on the incident time (occurred, docs/incidents.md's
    rule) and, where the file has it, on the report time too: the study does
    not say which it used.
    """
    t = _local_times(inc)
    n = len(inc)
    rows = _time_claims(t, "occurred")
    if "reported" in inc and inc["reported"].notna().any():
        rep = inc["reported"].notna().to_numpy()
        tr = pd.DatetimeIndex(pd.to_datetime(inc["reported"][rep], utc=True)).tz_convert(t.tz)
        rows += _time_claims(tr, "reported")
    groups = inc["offense_group"].astype(str) if "offense_group" in inc else pd.Series([""] * n)
    theft = float((groups == "theft").mean()) if n else 0.0
    theft_mvt = float(groups.isin(["theft", "motor_vehicle_theft"]).mean()) if n else 0.0
    top = inc["offense"].astype(str).value_counts()
    top3 = "; ".join(f"{k} ({v / n:.1%})" for k, v in top.head(3).items())
    rows += [
        {
            "claim": "theft share",
            "study": "theft over 60 %",
            "data": f"theft {theft:.1%} (with motor-vehicle theft {theft_mvt:.1%})",
            "value": round(theft, 4),
            "verdict": "supported" if theft > STUDY_THEFT_SHARE else "not supported",
        },
        {
            "claim": "top three offenses",
            "study": "the three most frequent offenses",
            "data": top3,
            "value": "; ".join(top.head(3).index),
            "verdict": "computed",
        },
    ]
    out = pd.DataFrame(rows)
    out.insert(2, "incidents", n)
    basis = inc["reported"] if "reported" in inc and inc["reported"].notna().any() else inc["time"]
    tb = pd.DatetimeIndex(pd.to_datetime(basis.dropna(), utc=True)).tz_convert(t.tz)
    out.insert(3, "reported_period", f"{tb.min().date()} .. {tb.max().date()}" if n else "")
    return out


def _markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(str(r[c]).replace("|", "/") for c in cols) + " |")
    return "\n".join(lines) + "\n"


def _bar(
    path: Path, labels: list[str], values: np.ndarray, title: str, *, horizontal: bool = False
) -> None:
    fig = Figure(figsize=(8, 4.5 if not horizontal else max(3.0, 0.35 * len(labels))))
    ax = fig.subplots()
    if horizontal:
        ax.barh(labels[::-1], values[::-1], color="#4c72b0")
        ax.set_xlabel("incidents")
    else:
        ax.bar(labels, values, color="#4c72b0")
        ax.set_ylabel("incidents")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _zones_for_heatmap(
    city: str, inc: pd.DataFrame, data_dir: Path | None
) -> tuple[str, np.ndarray]:
    from forecasting.space.zones import admin_zones, h3_zones_for_points

    level = HEATMAP_LEVEL.get(city)
    if level is not None and data_dir is not None:
        zones = admin_zones(city, level, data_dir=data_dir)
    else:
        level = "h3 res 9"
        zones = h3_zones_for_points(inc["lon"].to_numpy(), inc["lat"].to_numpy(), res=9)
    return level, zones.assign(inc["lon"].to_numpy(), inc["lat"].to_numpy())


def _outline(city: str, inc: pd.DataFrame, data_dir: Path | None) -> Any:
    from forecasting.space.zones import city_outline

    if city in ("dc", "seattle") and data_dir is not None:
        return city_outline(city, data_dir=data_dir)
    return shapely.convex_hull(
        shapely.multipoints(np.column_stack([inc["lon"], inc["lat"]]))
    ).buffer(0.002)


def kde_map(path: Path, inc: pd.DataFrame, outline: Any, title: str) -> None:
    """Gaussian KDE of incident locations (binned, then smoothed) inside the city outline."""
    lon0 = shapely.centroid(outline).x
    utm = pyproj.CRS.from_epsg(32600 + int((lon0 + 180) // 6) + 1)
    fwd = pyproj.Transformer.from_crs("EPSG:4326", utm, always_xy=True)
    x, y = fwd.transform(inc["lon"].to_numpy(), inc["lat"].to_numpy())
    ol = shapely.transform(outline, lambda c: np.column_stack(fwd.transform(c[:, 0], c[:, 1])))
    x0, y0, x1, y1 = ol.bounds
    nx = max(2, int((x1 - x0) / KDE_CELL_M))
    ny = max(2, int((y1 - y0) / KDE_CELL_M))
    hist, xe, ye = np.histogram2d(x, y, bins=[nx, ny], range=[[x0, x1], [y0, y1]])
    dens = gaussian_filter(hist, KDE_MAP_BANDWIDTH_M / KDE_CELL_M) / (KDE_CELL_M / 1000) ** 2
    cx, cy = np.meshgrid((xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2, indexing="ij")
    inside = shapely.contains_xy(ol, cx, cy)
    dens = np.where(inside, dens, np.nan)
    fig = Figure(figsize=(7, 7 * (y1 - y0) / max(x1 - x0, 1)))
    ax = fig.subplots()
    im = ax.imshow(
        dens.T, origin="lower", extent=(x0, x1, y0, y1), cmap="inferno", norm=PowerNorm(0.5)
    )
    for poly in getattr(ol, "geoms", [ol]):
        bx, by = poly.exterior.xy
        ax.plot(bx, by, color="black", lw=0.8)
    fig.colorbar(im, ax=ax, label="incidents per km² (KDE, bw 150 m)", shrink=0.7)
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def explore(
    city: str,
    *,
    incidents_parquet: str | Path | None,
    out_dir: str | Path,
    data_dir: Path | None,
) -> Path:
    """Write the figures (PNG), their tables (CSV) and claims.csv / claims.md into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    inc = load_incidents(city, incidents_parquet=incidents_parquet, data_dir=data_dir)
    if len(inc) == 0:
        msg = f"explore --city {city}: no incidents to explore"
        raise ExploreError(msg)
    t = _local_times(inc)
    by_hour = np.bincount(t.hour, minlength=24)
    by_day = np.bincount(t.day_of_week, minlength=7)
    offenses = inc["offense"].astype(str).value_counts()
    pd.DataFrame({"hour": range(24), "incidents": by_hour}).to_csv(out / "by_hour.csv", index=False)
    pd.DataFrame({"weekday": WEEKDAYS, "incidents": by_day}).to_csv(
        out / "by_weekday.csv", index=False
    )
    offenses.rename_axis("offense").rename("incidents").reset_index().to_csv(
        out / "by_offense.csv", index=False
    )
    _bar(
        out / "by_hour.png",
        [str(h) for h in range(24)],
        by_hour,
        f"{city}: incidents by local hour",
    )
    _bar(out / "by_weekday.png", [d[:3] for d in WEEKDAYS], by_day, f"{city}: incidents by weekday")
    top = offenses.head(20)
    _bar(
        out / "by_offense.png",
        list(top.index),
        top.to_numpy(),
        f"{city}: offenses",
        horizontal=True,
    )

    level, zone_of = _zones_for_heatmap(city, inc, data_dir)
    zh = pd.crosstab(pd.Series(zone_of, name="zone"), pd.Series(t.hour, name="hour"))
    zh = zh.reindex(columns=range(24), fill_value=0)
    zh = zh.loc[zh.sum(axis=1).sort_values(ascending=False).index]
    zh.to_csv(out / "zone_hour.csv")
    fig = Figure(figsize=(10, max(4.0, 0.18 * len(zh) + 1.5)))
    ax = fig.subplots()
    im = ax.imshow(zh.to_numpy(), aspect="auto", cmap="viridis")
    ax.set_yticks(range(len(zh)), [str(z) for z in zh.index], fontsize=6)
    ax.set_xticks(range(24), [str(h) for h in range(24)], fontsize=7)
    ax.set_xlabel("local hour")
    ax.set_title(f"{city}: incidents by {level} x hour of day")
    fig.colorbar(im, ax=ax, label="incidents")
    fig.tight_layout()
    fig.savefig(out / "zone_hour_heatmap.png", dpi=110)

    kde_map(out / "kde_map.png", inc, _outline(city, inc, data_dir), f"{city}: incident density")
    claims = claims_table(inc)
    claims.to_csv(out / "claims.csv", index=False)
    (out / "claims.md").write_text(
        f"# {city}: the study's statements and the data\n\n" + _markdown(claims)
    )
    return out
