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

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from forecasting.evaluation.metrics import (
    daily_ranking_scores,
    hit_rate,
    mae,
    poisson_deviance,
    rmse,
)
from forecasting.models.baselines import (
    Forecaster,
    HourOfWeekAverage,
    LongTermCounts,
    ProspectiveHotspot,
    RecentCounts,
    StaticKDE,
    history_view,
    target_array,
)
from forecasting.models.mohler import MohlerGrid
from forecasting.space.tensors import HourlyTensor
from patrol_io.shifts import SHIFTS, shift_codes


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


def daily_sums(
    values: np.ndarray, days: list[tuple[int, int]], mask: np.ndarray | None = None
) -> np.ndarray:
    """Per-day totals ``[D, Z]`` of hourly ``values`` (only the hours of ``mask`` when given)."""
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
    actual_daily = daily_sums(rf.actual, days)
    shift_of = np.array(list(SHIFTS))[shift_codes(np.asarray(rf.hours.hour))]
    rows, shift_rows = [], []
    for name, pred in rf.pred.items():
        row: dict[str, Any] = {
            "model": name,
            "mae": mae(pred, rf.actual),
            "rmse": rmse(pred, rf.actual),
            "poisson_deviance": poisson_deviance(pred, rf.actual),
        }
        row.update(daily_ranking_scores(daily_sums(pred, days), actual_daily, area_km2))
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
                daily_ranking_scores(
                    daily_sums(pred, days, m), daily_sums(rf.actual, days, m), area_km2
                )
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
        edge_pred = (self.share @ daily_sums(pred, days).T).T  # [D, E]
        edge_actual = daily_sums(self.actual_by_hour, days)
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
    from patrol_io.scenario_file import risk_table_paths

    scenario_dir = Path(scenario_dir)
    spec = read_scenario(scenario_dir)
    net = read_net(scenario_dir / str(spec["net"]))
    edges = net.edges.reset_index(drop=True)
    e_index = pd.Index(edges["edge_id"].astype(str))
    z_index = pd.Index(tensor.zone_ids)
    ez_path = risk_table_paths(scenario_dir, spec)["edge_zone"]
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
