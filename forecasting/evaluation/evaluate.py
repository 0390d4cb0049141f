"""Rolling-origin evaluation of every forecaster on held-out later months; the leaderboard.

Protocol: each model is fitted once on the training months; then, for every
day of the test months, it forecasts that day's hours from local midnight,
seeing only the history before that midnight (the observed test days before
it included: that is what a daily deployment sees). Metrics:

- hourly per zone: MAE, RMSE, mean Poisson deviance;
- per day, zones ranked by forecast density: hit rate and PAI at 1, 5 and
  10 % of the area, pooled over days (days weigh by their crime);
- the same per shift (DAY 07–15, EVENING 15–23, MIDNIGHT 23–07 of that
  forecast day), and, with a scenario, at 5 % of road length (incidents
  snapped to the scenario's edges, forecast spread by ``edge_zone`` shares).

"Best baseline" = the best non-ST-GCN model on the same zones and days.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from forecasting.evaluation.metrics import (
    COVERAGES,
    coverage_curve,
    daily_ranking_scores,
    hit_rate,
    mae,
    poisson_deviance,
    rmse,
)
from forecasting.incidents.schema import SHIFTS, shift_of_hour
from forecasting.models.baselines import (
    Forecaster,
    HourOfWeekAverage,
    LongTermCounts,
    ProspectiveHotspot,
    RecentCounts,
    StaticKDE,
    history_view,
    target_array,
    zone_areas_km2,
)
from forecasting.models.mohler import MohlerGrid
from forecasting.space.tensors import HourlyTensor

CURVE_COVERAGES = np.array([0.005, 0.01, 0.02, 0.03, 0.05, 0.075, 0.10, 0.15, 0.20, 0.30])


class EvaluationError(ValueError):
    """An evaluation that cannot run as asked (the message says what to change)."""


def baseline_models(*, target: str = "severity") -> list[Forecaster]:
    return [
        LongTermCounts(target=target),
        RecentCounts(target=target),
        HourOfWeekAverage(target=target),
        StaticKDE(target=target),
        ProspectiveHotspot(target=target),
        MohlerGrid(target=target),
    ]


@dataclass
class RollingForecast:
    """Forecasts of each model for every test hour, aligned with ``hours``."""

    hours: pd.DatetimeIndex  # test hours (local)
    actual: np.ndarray  # [T_test, Z]
    pred: dict[str, np.ndarray] = field(default_factory=dict)  # name -> [T_test, Z]
    fit_seconds: dict[str, float] = field(default_factory=dict)
    predict_seconds: dict[str, float] = field(default_factory=dict)  # per day, median
    described: dict[str, dict[str, Any]] = field(default_factory=dict)


def day_slices(hours: pd.DatetimeIndex) -> list[tuple[int, int]]:
    """``[a, b)`` index ranges of each local calendar day in ``hours`` (23/24/25 long)."""
    days = np.asarray(hours.normalize().asi8)
    cuts = np.flatnonzero(np.diff(days)) + 1
    edges = np.concatenate([[0], cuts, [len(hours)]])
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def local_index(tensor: HourlyTensor, date: str | pd.Timestamp) -> int:
    """Index of local midnight of ``date`` in the tensor's hours (clear error if absent)."""
    tz = tensor.hours.tz
    ts = pd.Timestamp(date)
    ts = ts.tz_localize(tz) if ts.tzinfo is None else ts.tz_convert(tz)
    i = int(np.searchsorted(tensor.hours, ts))
    if ts > tensor.hours[-1] + pd.Timedelta(hours=1):
        msg = (
            f"date {date} is after the tensor's last hour {tensor.hours[-1]}: "
            "build the tensor over the whole evaluation window"
        )
        raise EvaluationError(msg)
    return i


def rolling_forecasts(
    models: Sequence[Forecaster],
    tensor: HourlyTensor,
    *,
    fit_start: str,
    test_start: str,
    test_end: str,
    incidents: pd.DataFrame | None = None,
    target: str = "severity",
    log: Any = print,
) -> RollingForecast:
    """Fit each model on [fit_start, test_start); forecast each test day from its midnight."""
    a = local_index(tensor, fit_start)
    s = local_index(tensor, test_start)
    e = local_index(tensor, test_end)
    if s - a < 24 * 60:
        msg = f"only {(s - a) // 24} training days before {test_start}: need at least 60"
        raise EvaluationError(msg)
    if e <= s:
        msg = f"no test hours in [{test_start}, {test_end}) in the tensor"
        raise EvaluationError(msg)
    train = history_view(tensor, s, start=a)
    test_hours = tensor.hours[s:e]
    out = RollingForecast(hours=test_hours, actual=np.asarray(target_array(tensor, target)[s:e]))
    days = day_slices(test_hours)
    for model in models:
        t0 = time.perf_counter()
        model.fit(train, incidents=incidents)
        out.fit_seconds[model.name] = time.perf_counter() - t0
        pred = np.zeros((e - s, tensor.n_zones))
        per_day = []
        for da, db in days:
            t1 = time.perf_counter()
            pred[da:db] = model.predict(history_view(tensor, s + da, start=a), horizon=db - da)
            per_day.append(time.perf_counter() - t1)
        out.pred[model.name] = pred
        out.predict_seconds[model.name] = float(np.median(per_day))
        out.described[model.name] = model.describe()
        log(
            f"  {model.name}: fit {out.fit_seconds[model.name]:.1f} s, "
            f"{1000 * out.predict_seconds[model.name]:.1f} ms per day"
        )
    return out


def _daily(values: np.ndarray, days: list[tuple[int, int]], mask: np.ndarray | None = None):
    rows = []
    for a, b in days:
        v = values[a:b]
        if mask is not None:
            v = v[mask[a:b]]
        rows.append(v.sum(axis=0))
    return np.asarray(rows)


def score(
    rf: RollingForecast,
    *,
    area_km2: np.ndarray,
    edge_eval: EdgeEvaluation | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(leaderboard: one row per model, per-shift table: model × shift)."""
    days = day_slices(rf.hours)
    actual_daily = _daily(rf.actual, days)
    shift_of = np.array([shift_of_hour(int(h)) for h in rf.hours.hour])
    rows, shift_rows = [], []
    for name, pred in rf.pred.items():
        row: dict[str, Any] = {
            "model": name,
            "mae": mae(pred, rf.actual),
            "rmse": rmse(pred, rf.actual),
            "poisson_deviance": poisson_deviance(pred, rf.actual),
        }
        row.update(daily_ranking_scores(_daily(pred, days), actual_daily, area_km2))
        if edge_eval is not None:
            row.update(edge_eval.scores(pred, days))
        row["fit_s"] = rf.fit_seconds.get(name)
        row["predict_s_per_day"] = rf.predict_seconds.get(name)
        rows.append(row)
        for shift in SHIFTS:
            m = shift_of == shift
            sr: dict[str, Any] = {"model": name, "shift": shift}
            sr["mae"] = mae(pred[m], rf.actual[m])
            sr.update(
                daily_ranking_scores(_daily(pred, days, m), _daily(rf.actual, days, m), area_km2)
            )
            shift_rows.append(sr)
    board = pd.DataFrame(rows).sort_values("pai@5%", ascending=False).reset_index(drop=True)
    return board, pd.DataFrame(shift_rows)


def best_baseline(board: pd.DataFrame, *, metric: str = "pai@5%", model: str = "stgcn") -> str:
    others = board[~board["model"].astype(str).str.startswith(model)]  # stgcn and its ablations
    return str(others.loc[others[metric].idxmax(), "model"])


def training_view(tensor: HourlyTensor, *, fit_start: str, test_start: str) -> HourlyTensor:
    """The hours [fit_start, test_start) a model is fitted on (no test hour in them)."""
    return history_view(
        tensor, local_index(tensor, test_start), start=local_index(tensor, fit_start)
    )


def evaluate_models(
    models: Sequence[Forecaster],
    tensor: HourlyTensor,
    incidents: pd.DataFrame,
    *,
    split: Split,
    out_dir: Path,
    target: str = "severity",
    scenario_dir: str | Path | None = None,
    log: Any = print,
    **extra: Any,
) -> tuple[pd.DataFrame, list[Path]]:
    """Rolling-origin forecasts of ``models``, scored; leaderboard, plots and summary in ``out_dir``.

    With ``scenario_dir``, also hit rate and PAI at 5 % of its road length. A
    trained ST-GCN is saved beside the leaderboard (``stgcn.pt``).
    """
    rf = rolling_forecasts(
        models, tensor, incidents=incidents, target=target, log=log, **split.as_dict()
    )
    edge = None
    if scenario_dir is not None:
        edge = edge_evaluation(scenario_dir, tensor, incidents, rf, target=target)
    area = zone_areas_km2(tensor)
    board, shifts = score(rf, area_km2=area, edge_eval=edge)
    paths = write_leaderboard(board, shifts, out_dir)
    paths.append(plot_curves(rf, area, out_dir))
    show = [m for m in ("stgcn", "kde", "mohler") if m in rf.pred][:3] or list(rf.pred)[:2]
    paths.append(plot_sample_day(rf, tensor, out_dir, models=show))
    paths.append(write_summary(board, rf, out_dir, **extra, zones=tensor.n_zones))
    for m in models:
        if m.name == "stgcn" and hasattr(m, "save"):
            paths.append(m.save(out_dir / "stgcn.pt"))
    return board, paths


# --------------------------------------------------------------------------- road length


@dataclass
class EdgeEvaluation:
    """Hit rate / PAI at a share of road length on a scenario's network."""

    edge_ids: list[str]
    length_m: np.ndarray  # [E]
    share: Any  # scipy sparse [E, Z]: edge share of each zone's risk
    actual_by_hour: np.ndarray  # [T_test, E] target of incidents snapped to each edge
    coverages: tuple[float, ...] = (0.05,)

    def scores(self, pred: np.ndarray, days: list[tuple[int, int]]) -> dict[str, float]:
        out: dict[str, float] = {}
        edge_pred = (self.share @ _daily(pred, days).T).T  # [D, E]
        edge_actual = _daily(self.actual_by_hour, days)
        for c in self.coverages:
            caught = total = 0.0
            for d in range(len(days)):
                tot = edge_actual[d].sum()
                if tot > 0:
                    caught += (
                        hit_rate(edge_pred[d], edge_actual[d], self.length_m, coverage=c) * tot
                    )
                    total += tot
            pct = round(c * 100)
            hr = caught / total if total > 0 else float("nan")
            out[f"road_hit_rate@{pct}%"] = hr
            out[f"road_pai@{pct}%"] = hr / c
        return out


def edge_evaluation(
    scenario_dir: str | Path,
    tensor: HourlyTensor,
    incidents: pd.DataFrame,
    rf: RollingForecast,
    *,
    target: str = "severity",
) -> EdgeEvaluation:
    """Snap the test incidents to the scenario's edges; read its ``edge_zone`` shares."""
    import scipy.sparse as sp

    from forecasting.pipeline import read_scenario
    from forecasting.space.net_geometry import read_net
    from forecasting.space.snap import snap_incidents

    scenario_dir = Path(scenario_dir)
    spec = read_scenario(scenario_dir)
    net = read_net(scenario_dir / str(spec["net"]))
    edges = net.edges.reset_index(drop=True)
    e_index = pd.Index(edges["edge_id"].astype(str))
    z_index = pd.Index(tensor.zone_ids)
    ez_path = scenario_dir / str(
        (spec.get("risk") or {}).get("edge_zone", "risk/edge_zone.parquet")
    )
    ez = pd.read_parquet(ez_path) if ez_path.is_file() else None
    if ez is not None and (z_index.get_indexer(ez["zone_id"].astype(str)) >= 0).mean() > 0.9:
        ok = z_index.get_indexer(ez["zone_id"].astype(str)) >= 0
        ok &= e_index.get_indexer(ez["edge_id"].astype(str)) >= 0
        ez = ez[ok]
        rows = e_index.get_indexer(ez["edge_id"].astype(str))
        cols = z_index.get_indexer(ez["zone_id"].astype(str))
        vals = ez["share"].to_numpy(float)
    else:
        # the scenario's edge_zone is on other zones: give each edge to the zone of its
        # midpoint, sharing the zone's risk in proportion to road length
        from scipy.spatial import cKDTree

        from forecasting.models.baselines import project_m, zone_areas_km2, zone_centroids

        mx, my = net.edge_midpoints_xy()
        lon, lat = net.xy_to_lonlat(mx, my)
        zlat, zlon = zone_centroids(tensor)
        lat0, lon0 = float(np.mean(zlat)), float(np.mean(zlon))
        dist, zi = cKDTree(project_m(zlat, zlon, lat0, lon0)).query(project_m(lat, lon, lat0, lon0))
        radius = 1.2 * np.sqrt(zone_areas_km2(tensor) * 1e6 / np.pi)
        inside = dist <= radius[zi]
        length = edges["length_m"].to_numpy(float)
        zone_len = np.bincount(zi[inside], weights=length[inside], minlength=len(z_index))
        rows = np.flatnonzero(inside)
        cols = zi[inside]
        vals = length[inside] / zone_len[cols]
    share = sp.csr_matrix((vals, (rows, cols)), shape=(len(e_index), len(z_index)))
    t = pd.DatetimeIndex(pd.to_datetime(incidents["time"], utc=True)).tz_convert(rf.hours.tz)
    in_test = np.asarray((t >= rf.hours[0]) & (t < rf.hours[-1] + pd.Timedelta(hours=1)))
    test_inc = incidents.loc[in_test].reset_index(drop=True)
    snapped = snap_incidents(test_inc, net)
    st = snapped.table
    good = (st["status"] == "snapped").to_numpy().copy()
    # floor in UTC: local hours are ambiguous on the DST fall-back day
    hour = rf.hours.get_indexer(
        pd.DatetimeIndex(t[in_test]).tz_convert("UTC").floor("h").tz_convert(rf.hours.tz)
    )
    ei = e_index.get_indexer(st["edge_id"].astype(str))
    good &= (hour >= 0) & (ei >= 0)
    w = test_inc["severity"].to_numpy(float) if target == "severity" else np.ones(len(test_inc))
    actual = np.zeros((len(rf.hours), len(e_index)))
    np.add.at(actual, (hour[good], ei[good]), w[good])
    return EdgeEvaluation(
        edge_ids=list(e_index),
        length_m=edges["length_m"].to_numpy(float),
        share=share,
        actual_by_hour=actual,
    )


# --------------------------------------------------------------------------- outputs


def write_leaderboard(board: pd.DataFrame, shifts: pd.DataFrame, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "leaderboard.csv", out_dir / "leaderboard.md", out_dir / "by_shift.csv"]
    board.to_csv(paths[0], index=False)
    shifts.to_csv(paths[2], index=False)
    cols = [c for c in board.columns if c not in ("fit_s", "predict_s_per_day")]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in board.iterrows():
        cells = [str(r[c]) if c == "model" else f"{float(r[c]):.4g}" for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Per shift (hit rate / PAI at 5 % of area):", ""]
    lines += ["| model | shift | hit_rate@5% | pai@5% | mae |", "|---|---|---|---|---|"]
    for _, r in shifts.iterrows():
        lines.append(
            f"| {r['model']} | {r['shift']} | {r['hit_rate@5%']:.4g} | {r['pai@5%']:.4g} | "
            f"{r['mae']:.4g} |"
        )
    paths[1].write_text("\n".join(lines) + "\n")
    return paths


def plot_curves(rf: RollingForecast, area_km2: np.ndarray, out_dir: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    days = day_slices(rf.hours)
    actual = _daily(rf.actual, days)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, pred in rf.pred.items():
        p = _daily(pred, days)
        hr = np.zeros(len(CURVE_COVERAGES))
        tot = actual.sum()
        for d in range(len(days)):
            if actual[d].sum() > 0:
                hr += coverage_curve(p[d], actual[d], area_km2, coverages=list(CURVE_COVERAGES)) * (
                    actual[d].sum() / tot
                )
        style = "-" if name == "stgcn" else "--"
        ax1.plot(100 * CURVE_COVERAGES, hr, style, marker="o", ms=3, label=name)
        ax2.plot(100 * CURVE_COVERAGES, hr / CURVE_COVERAGES, style, marker="o", ms=3, label=name)
    ax1.plot(100 * CURVE_COVERAGES, CURVE_COVERAGES, ":", color="grey", label="random")
    ax1.set(xlabel="area flagged (%)", ylabel="hit rate", title="Hit rate vs coverage")
    ax2.set(xlabel="area flagged (%)", ylabel="PAI", title="PAI vs coverage")
    ax1.legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "coverage_curves.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_sample_day(
    rf: RollingForecast,
    tensor: HourlyTensor,
    out_dir: Path,
    *,
    models: Sequence[str],
    day: int | None = None,
) -> Path:
    """Forecast vs actual maps of one test day (hexagons when zones are H3 cells)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    days = day_slices(rf.hours)
    actual = _daily(rf.actual, days)
    d = int(np.argmax(actual.sum(axis=1))) if day is None else day
    polys = _zone_polygons(tensor)
    panels = [("actual", actual[d])] + [(m, _daily(rf.pred[m], days)[d]) for m in models]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 4.4))
    for ax, (title, values) in zip(np.atleast_1d(axes), panels, strict=True):
        vmax = float(np.quantile(values, 0.995)) or 1.0
        if polys is not None:
            coll = PolyCollection(polys, array=values, cmap="magma_r", edgecolors="none")
            coll.set_clim(0, vmax)
            ax.add_collection(coll)
            ax.autoscale_view()
        else:
            ax.scatter(tensor.zone_lon, tensor.zone_lat, c=values, s=8, cmap="magma_r", vmax=vmax)
        ax.set_title(f"{title}\n{rf.hours[days[d][0]].date()}")
        ax.set_aspect(1.3)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path = out_dir / "sample_day_maps.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _zone_polygons(tensor: HourlyTensor) -> list[np.ndarray] | None:
    try:
        import h3

        return [np.array([(lo, la) for la, lo in h3.cell_to_boundary(z)]) for z in tensor.zone_ids]
    except Exception:
        return None


def write_summary(board: pd.DataFrame, rf: RollingForecast, out_dir: Path, **extra: Any) -> Path:
    best = best_baseline(board) if "stgcn" in set(board["model"]) else None
    summary: dict[str, Any] = {
        "test_start": str(rf.hours[0]),
        "test_end": str(rf.hours[-1]),
        "test_days": len(day_slices(rf.hours)),
        "models": rf.described,
        **extra,
    }
    if best is not None:
        st = board.set_index("model")
        summary["best_baseline"] = best
        for c in COVERAGES:
            k = f"pai@{round(c * 100)}%"
            best_k = best_baseline(board, metric=k)
            summary[f"stgcn_{k}_vs_best_baseline"] = float(st.loc["stgcn", k] / st.loc[best_k, k])
            summary[f"best_baseline_{k}"] = best_k
    path = out_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, default=str))
    return path


# --------------------------------------------------------------------------- city data

MAX_CATEGORIES = 8
INCIDENT_COLUMNS = ["incident_id", "time", "lat", "lon", "severity", "offense_group"]


@dataclass(frozen=True)
class Split:
    """Fit on local dates [fit_start, test_start), test on [test_start, test_end) (end exclusive)."""

    fit_start: str
    test_start: str
    test_end: str

    def as_dict(self) -> dict[str, str]:
        return {
            "fit_start": self.fit_start,
            "test_start": self.test_start,
            "test_end": self.test_end,
        }


def read_city_incidents(
    city: str, inputs: Sequence[str | Path], *, data_dir: str | Path | None = None
) -> pd.DataFrame:
    """The incidents of ``inputs``: ingested Parquet files as they are, raw files ingested here."""
    from forecasting.incidents.ingest import ingest
    from forecasting.pipeline import read_incidents

    paths = [Path(p) for p in inputs]
    if paths and all(p.suffix == ".parquet" for p in paths):
        frames = [read_incidents(p) for p in paths]
        missing = [str(p) for p, f in zip(paths, frames, strict=True) if "offense_group" not in f]
        if missing:
            msg = f"{missing[0]}: no offense_group column; make it with `patrol data ingest`"
            raise EvaluationError(msg)
        return pd.concat([f[INCIDENT_COLUMNS] for f in frames], ignore_index=True)
    return ingest(city, paths, data_dir=data_dir).incidents.select(INCIDENT_COLUMNS).to_pandas()


def _cache_key(city: str, inputs: Sequence[str | Path], h3_res: int, split: Split) -> str:
    """Names the cached tensor after everything it is built from (files by size and mtime)."""
    files = []
    for p in sorted(Path(i).resolve() for i in inputs):
        st = p.stat()
        files.append([str(p), st.st_size, st.st_mtime_ns])
    doc = {"city": city, "h3_res": h3_res, "split": split.as_dict(), "files": files}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:12]


def load_city(
    city: str,
    inputs: Sequence[str | Path],
    *,
    split: Split,
    data_dir: str | Path,
    h3_res: int = 8,
    cache_dir: str | Path | None = None,
) -> tuple[HourlyTensor, pd.DataFrame]:
    """The city's zone × hour tensor (H3 over its outline) over the split, and its incidents.

    ``inputs`` are ingested Parquet files or raw crime files (ingested with the
    boundary files of ``data_dir``); built with the project's own stages
    (``forecasting.incidents.ingest`` → ``forecasting.pipeline.zones_for`` →
    ``build_hourly_tensor``) and cached under ``cache_dir`` when given.
    """
    from forecasting.incidents.ingest import CITY_TIMEZONES

    if city not in CITY_TIMEZONES:
        msg = f"unknown city {city!r}: choose one of {sorted(CITY_TIMEZONES)}"
        raise EvaluationError(msg)
    missing = [str(f) for f in inputs if not Path(f).exists()]
    if missing:
        msg = f"incident files for {city} not found: {missing[:3]}"
        raise FileNotFoundError(msg)
    cache = None
    if cache_dir is not None:
        cache = Path(cache_dir) / f"{city}-h3r{h3_res}-{_cache_key(city, inputs, h3_res, split)}"
        if (cache.with_suffix(".npz")).is_file() and (cache.with_suffix(".parquet")).is_file():
            return HourlyTensor.load(cache.with_suffix(".npz")), pd.read_parquet(
                cache.with_suffix(".parquet")
            )
    from forecasting.pipeline import zones_for
    from forecasting.space.build_tensors import build_hourly_tensor

    incidents = read_city_incidents(city, inputs, data_dir=data_dir)
    # category arrays are [T, Z] each: keep the main offense groups, pool the rest
    top = incidents["offense_group"].value_counts().index[:MAX_CATEGORIES]
    incidents["offense_group"] = incidents["offense_group"].where(
        incidents["offense_group"].isin(top), "other"
    )
    tz = CITY_TIMEZONES[city]
    zones = zones_for(city=city, level="h3", h3_res=h3_res, data_dir=data_dir)
    tensor = build_hourly_tensor(
        incidents,
        zones,
        start=pd.Timestamp(split.fit_start, tz=tz),
        end=pd.Timestamp(split.test_end, tz=tz),
        timezone=tz,
    )
    tensor.hours = tensor.hours.as_unit("ns")  # HourlyTensor.save stores asi8 as nanoseconds
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tensor.save(cache.with_suffix(".npz"))
        incidents.to_parquet(cache.with_suffix(".parquet"))
    return tensor, incidents
