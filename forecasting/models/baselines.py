"""The forecasts every crime analyst uses, behind one ``Forecaster`` interface.

A forecaster is fitted on the training months, then asked, at each origin, for
the next hours given only the history up to that origin
(``predict(history, horizon=…)`` forecasts the hours that follow
``history.hours[-1]``). So nothing a model sees at prediction can come from
after the origin, and anything static it learns (KDE shares, background
rates, normalisation) comes from ``fit`` — the training months only.

Predictions are the expected *target* per zone-hour (``"severity"``:
severity-weighted incidents, the risk of docs/risk.md; or ``"counts"``). Count-type
baselines are per-zone rates spread over the hours with the city-wide
hour-of-week profile of the history, so their hourly errors are fair; their
ranking of zones is that of the rate alone.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy.ndimage import gaussian_filter
from scipy.spatial import cKDTree

from forecasting.evaluation.metrics import daily_ranking_scores
from forecasting.space.tensors import HourlyTensor

TARGETS = ("severity", "counts")
EARTH_RADIUS_M = 6_371_008.8


class ForecastInputError(ValueError):
    """A forecaster was given data it cannot use (the message says what to pass)."""


def target_array(tensor: HourlyTensor, target: str) -> np.ndarray:
    if target == "severity":
        return tensor.severity
    if target == "counts":
        return tensor.counts
    msg = f"target {target!r} is not one of {TARGETS}"
    raise ForecastInputError(msg)


def hour_of_week(hours: pd.DatetimeIndex) -> np.ndarray:
    """0..167, Monday 00:00 local = 0."""
    return np.asarray(hours.dayofweek * 24 + hours.hour, dtype=np.int64)


def future_hours(history: HourlyTensor, horizon: int) -> pd.DatetimeIndex:
    """The ``horizon`` local hours after the history's last hour (DST-aware)."""
    last = history.hours[-1]
    start = (last.tz_convert("UTC") + pd.Timedelta(hours=1)).tz_convert(last.tz)
    return pd.date_range(start, periods=horizon, freq="h")


def history_view(tensor: HourlyTensor, end: int, start: int = 0) -> HourlyTensor:
    """Hours ``[start, end)`` of a tensor as array views (no copy)."""
    return HourlyTensor(
        zone_ids=tensor.zone_ids,
        hours=tensor.hours[start:end],
        counts=tensor.counts[start:end],
        severity=tensor.severity[start:end],
        adjacency=tensor.adjacency,
        by_category={k: v[start:end] for k, v in tensor.by_category.items()},
        zone_area_km2=tensor.zone_area_km2,
        zone_lat=tensor.zone_lat,
        zone_lon=tensor.zone_lon,
        calendar=None if tensor.calendar is None else tensor.calendar.iloc[start:end],
    )


def hour_of_week_profile(values: np.ndarray, hours: pd.DatetimeIndex) -> np.ndarray:
    """City-wide relative intensity per hour of week (mean 1 over the week).

    Shrunk towards flat by 168 / (168 + total), so a near-empty history does
    not zero out most hours of the week.
    """
    how = hour_of_week(hours)
    total = values.sum(axis=1)
    sums = np.bincount(how, weights=total, minlength=168)
    n = np.bincount(how, minlength=168)
    prof = np.where(n > 0, sums / np.maximum(n, 1), 0.0)
    mean = prof[n > 0].mean() if (n > 0).any() else 0.0
    if mean <= 0:
        return np.ones(168)
    prof = np.where(n > 0, prof / mean, 1.0)
    # shrink towards flat when there is little to go on (λ ≈ 168 / (168 + events))
    lam = 168.0 / (168.0 + float(total.sum()))
    return (1.0 - lam) * prof + lam


class Forecaster(abc.ABC):
    """Fit on training months; forecast the hours after a history's end."""

    name: str = "forecaster"

    def __init__(self, *, target: str = "severity") -> None:
        if target not in TARGETS:
            msg = f"target {target!r} is not one of {TARGETS}"
            raise ForecastInputError(msg)
        self.target = target

    def fit(self, train: HourlyTensor, *, incidents: pd.DataFrame | None = None) -> Forecaster:
        """Learn what is static from the training months (default: nothing)."""
        return self

    @abc.abstractmethod
    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        """``[horizon, Z]`` expected target for the hours after ``history.hours[-1]``."""

    def describe(self) -> dict[str, Any]:
        """Parameters worth recording next to results."""
        return {"name": self.name, "target": self.target}


class Frozen(Forecaster):
    """An already fitted forecaster (e.g. a loaded checkpoint): ``fit`` keeps it as it is."""

    def __init__(self, inner: Forecaster) -> None:
        super().__init__(target=inner.target)
        self.inner = inner
        self.name = inner.name

    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        return self.inner.predict(history, horizon=horizon)

    def describe(self) -> dict[str, Any]:
        return {**self.inner.describe(), "frozen": True}


class _RateTimesProfile(Forecaster):
    """A per-zone rate spread over the coming hours by the city hour-of-week profile."""

    def zone_rate(self, history: HourlyTensor, values: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        values = target_array(history, self.target)
        rate = self.zone_rate(history, values)
        prof = hour_of_week_profile(values, history.hours)
        how = hour_of_week(future_hours(history, horizon))
        return (prof[how][:, None] * rate[None, :]).astype(np.float64)


class LongTermCounts(_RateTimesProfile):
    """Mean rate per zone over all history (the classic 'where crime always is')."""

    name = "long_term"

    def zone_rate(self, history: HourlyTensor, values: np.ndarray) -> np.ndarray:
        return values.mean(axis=0)


class RecentCounts(_RateTimesProfile):
    """Mean rate per zone over the last ``days`` days (default four weeks)."""

    name = "last_4_weeks"

    def __init__(self, *, target: str = "severity", days: int = 28) -> None:
        super().__init__(target=target)
        self.days = days

    def zone_rate(self, history: HourlyTensor, values: np.ndarray) -> np.ndarray:
        return values[-self.days * 24 :].mean(axis=0)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "days": self.days}


class HourOfWeekAverage(Forecaster):
    """Per zone and hour of week, the mean over the history."""

    name = "hour_of_week"

    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        values = target_array(history, self.target)
        how = hour_of_week(history.hours)
        onehot = sp.csr_matrix(
            (np.ones(len(how)), (how, np.arange(len(how)))), shape=(168, len(how))
        )
        sums = onehot @ values.astype(np.float64)
        n = np.bincount(how, minlength=168)[:, None]
        avg = np.where(n > 0, sums / np.maximum(n, 1), values.mean(axis=0)[None, :])
        return avg[hour_of_week(future_hours(history, horizon))]


# --------------------------------------------------------------------------- geometry


def zone_centroids(tensor: HourlyTensor) -> tuple[np.ndarray, np.ndarray]:
    """Zone centroid lat/lon: from the tensor, else from H3 ids."""
    if tensor.zone_lat is not None and tensor.zone_lon is not None:
        return np.asarray(tensor.zone_lat, float), np.asarray(tensor.zone_lon, float)
    try:
        import h3

        pts = [h3.cell_to_latlng(z) for z in tensor.zone_ids]
    except Exception as exc:
        msg = (
            "the tensor has no zone_lat/zone_lon and its zone ids are not H3 cells: "
            "build the tensor with zone centroids"
        )
        raise ForecastInputError(msg) from exc
    lat, lon = np.array(pts).T
    return lat, lon


def zone_areas_km2(tensor: HourlyTensor) -> np.ndarray:
    if tensor.zone_area_km2 is not None:
        return np.asarray(tensor.zone_area_km2, float)
    try:
        import h3

        return np.array([h3.cell_area(z, unit="km^2") for z in tensor.zone_ids])
    except Exception:
        return np.ones(tensor.n_zones)


def project_m(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    """Local equirectangular metres around (lat0, lon0): accurate to <0.1 % over a city."""
    x = np.radians(np.asarray(lon, float) - lon0) * EARTH_RADIUS_M * np.cos(np.radians(lat0))
    y = np.radians(np.asarray(lat, float) - lat0) * EARTH_RADIUS_M
    return np.column_stack([x, y])


# --------------------------------------------------------------------------- KDE


@dataclass
class _Raster:
    origin: np.ndarray  # [2] metres, lower-left pixel centre
    shape: tuple[int, int]  # (ny, nx)
    cell_m: float
    pixel_zone: np.ndarray  # [ny*nx] zone index or -1


class StaticKDE(Forecaster):
    """Gaussian KDE of training incidents, integrated over each zone.

    Incidents are block-level points, so small bandwidths matter: the
    bandwidth is chosen from ``bandwidths_m`` by PAI at 5 % of area on a
    validation month (the last ``validation_days`` of the training months,
    with the KDE fitted on the months before it), then the KDE is refitted on
    all training months. The density is rasterised (``cell_m`` pixels,
    Gaussian blur) and each pixel given to its nearest zone centroid, which
    for H3 hexagons is the hexagon itself. Zone shares sum to 1; the forecast
    is share × the history's city-wide rate × the hour-of-week profile.
    Without an incidents table the zone centroids, weighted by training
    totals, stand in for the points.
    """

    name = "kde"

    def __init__(
        self,
        *,
        target: str = "severity",
        bandwidths_m: tuple[float, ...] = (50.0, 100.0, 200.0, 400.0, 800.0, 1600.0),
        validation_days: int = 30,
        cell_m: float = 25.0,
    ) -> None:
        super().__init__(target=target)
        self.bandwidths_m = tuple(bandwidths_m)
        self.validation_days = validation_days
        self.cell_m = cell_m
        self.bandwidth_m: float | None = None
        self.shares: np.ndarray | None = None
        self.validation_pai5: dict[float, float] = {}

    def fit(self, train: HourlyTensor, *, incidents: pd.DataFrame | None = None) -> StaticKDE:
        lat, lon = zone_centroids(train)
        lat0, lon0 = float(np.mean(lat)), float(np.mean(lon))
        centres = project_m(lat, lon, lat0, lon0)
        area = zone_areas_km2(train)
        raster = self._raster(centres, area)
        t_end = train.hours[-1] + pd.Timedelta(hours=1)
        split = t_end - pd.Timedelta(days=self.validation_days)
        points, weights, times = self._points(train, incidents, centres, lat0, lon0)
        fit_mask = times < split
        val = train.slice_hours(split, t_end)
        if len(self.bandwidths_m) > 1 and fit_mask.any() and len(val.hours) >= 24:
            daily_actual = _daily_totals(target_array(val, self.target), val.hours)
            for h in self.bandwidths_m:
                shares = self._shares(points[fit_mask], weights[fit_mask], raster, h)
                pred = np.broadcast_to(shares, daily_actual.shape)
                score = daily_ranking_scores(pred, daily_actual, area, coverages=(0.05,))
                self.validation_pai5[h] = score["pai@5%"]
            self.bandwidth_m = max(self.validation_pai5, key=lambda k: self.validation_pai5[k])
        else:
            self.bandwidth_m = self.bandwidths_m[len(self.bandwidths_m) // 2]
        self.shares = self._shares(points, weights, raster, self.bandwidth_m)
        return self

    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        if self.shares is None:
            msg = "StaticKDE.predict called before fit"
            raise ForecastInputError(msg)
        values = target_array(history, self.target)
        total_rate = values.sum(axis=1).mean()
        prof = hour_of_week_profile(values, history.hours)
        how = hour_of_week(future_hours(history, horizon))
        return prof[how][:, None] * (total_rate * self.shares)[None, :]

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "bandwidth_m": self.bandwidth_m,
            "validation_pai5": {str(k): v for k, v in self.validation_pai5.items()},
        }

    # -- helpers
    def _points(
        self,
        train: HourlyTensor,
        incidents: pd.DataFrame | None,
        centres: np.ndarray,
        lat0: float,
        lon0: float,
    ) -> tuple[np.ndarray, np.ndarray, pd.DatetimeIndex]:
        """Training points (metres), weights and times; incidents after training are dropped."""
        start, end = train.hours[0], train.hours[-1] + pd.Timedelta(hours=1)
        if incidents is not None and len(incidents):
            missing = [c for c in ("time", "lat", "lon") if c not in incidents.columns]
            if missing:
                msg = (
                    f"incidents table lacks columns {missing}: pass the ingest's incidents.parquet"
                )
                raise ForecastInputError(msg)
            times = pd.DatetimeIndex(pd.to_datetime(incidents["time"], utc=True))
            keep = np.asarray((times >= start) & (times < end))
            inc = incidents.loc[keep]
            w = (
                inc["severity"].to_numpy(float)
                if self.target == "severity" and "severity" in inc
                else np.ones(len(inc))
            )
            pts = project_m(inc["lat"].to_numpy(), inc["lon"].to_numpy(), lat0, lon0)
            return pts, w, times[keep]
        values = target_array(train, self.target)
        rows, cols = np.nonzero(values)
        return centres[cols], values[rows, cols].astype(float), train.hours[rows]

    def _raster(self, centres: np.ndarray, area_km2: np.ndarray) -> _Raster:
        radius = 1.2 * np.sqrt(area_km2 * 1e6 / np.pi)  # a bit beyond the equal-area circle
        lo = centres.min(axis=0) - radius.max()
        hi = centres.max(axis=0) + radius.max()
        nx = int(np.ceil((hi[0] - lo[0]) / self.cell_m)) + 1
        ny = int(np.ceil((hi[1] - lo[1]) / self.cell_m)) + 1
        gx = lo[0] + self.cell_m * np.arange(nx)
        gy = lo[1] + self.cell_m * np.arange(ny)
        xx, yy = np.meshgrid(gx, gy)
        dist, idx = cKDTree(centres).query(np.column_stack([xx.ravel(), yy.ravel()]))
        zone = np.where(dist <= radius[idx], idx, -1)
        return _Raster(origin=lo, shape=(ny, nx), cell_m=self.cell_m, pixel_zone=zone)

    def _shares(
        self, points: np.ndarray, weights: np.ndarray, raster: _Raster, bandwidth_m: float
    ) -> np.ndarray:
        n_zones = int(raster.pixel_zone.max()) + 1 if raster.pixel_zone.size else 0
        ny, nx = raster.shape
        ij = np.floor((points - raster.origin) / raster.cell_m + 0.5).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        grid = np.zeros(ny * nx)
        np.add.at(grid, ij[ok, 1] * nx + ij[ok, 0], weights[ok])
        dens = gaussian_filter(
            grid.reshape(ny, nx), sigma=bandwidth_m / raster.cell_m, mode="constant"
        )
        inside = raster.pixel_zone >= 0
        mass = np.bincount(
            raster.pixel_zone[inside], weights=dens.ravel()[inside], minlength=n_zones
        )
        total = mass.sum()
        return mass / total if total > 0 else np.full(n_zones, 1.0 / max(n_zones, 1))


def _daily_totals(values: np.ndarray, hours: pd.DatetimeIndex) -> np.ndarray:
    """``[D, Z]`` sums per local calendar day."""
    days = hours.normalize()
    codes, uniq = pd.factorize(days)
    out = np.zeros((len(uniq), values.shape[1]))
    np.add.at(out, codes, values)
    return out


# --------------------------------------------------------------------------- hotspotting


class ProspectiveHotspot(Forecaster):
    """Prospective hotspotting (Bowers, Johnson & Pease 2004) on zones.

    Each past event in the last ``window_days`` adds 1/(1 + d) · 1/(1 + w) to
    the zones within ``bandwidth_m``, d the distance in zone spacings
    (rounded) and w its age in whole weeks. The resulting surface is
    scaled to the city's rate over the last four weeks and spread over the
    hours by the hour-of-week profile.
    """

    name = "prospective"

    def __init__(
        self, *, target: str = "severity", bandwidth_m: float = 1000.0, window_days: int = 56
    ) -> None:
        super().__init__(target=target)
        self.bandwidth_m = bandwidth_m
        self.window_days = window_days
        self._weights: sp.csr_matrix | None = None

    def fit(
        self, train: HourlyTensor, *, incidents: pd.DataFrame | None = None
    ) -> ProspectiveHotspot:
        lat, lon = zone_centroids(train)
        xy = project_m(lat, lon, float(np.mean(lat)), float(np.mean(lon)))
        tree = cKDTree(xy)
        spacing = float(np.median(tree.query(xy, k=2)[0][:, 1])) if len(xy) > 1 else 1.0
        pairs = tree.sparse_distance_matrix(
            tree, max(self.bandwidth_m, 0.0), output_type="coo_matrix"
        )
        steps = np.rint(pairs.data / spacing)
        w = sp.coo_matrix((1.0 / (1.0 + steps), (pairs.row, pairs.col)), shape=pairs.shape)
        self._weights = (w + sp.identity(len(xy), format="coo")).tocsr()
        # sparse_distance_matrix drops zero distances: the identity adds each zone to itself.
        return self

    def predict(self, history: HourlyTensor, *, horizon: int = 24) -> np.ndarray:
        if self._weights is None:
            msg = "ProspectiveHotspot.predict called before fit"
            raise ForecastInputError(msg)
        values = target_array(history, self.target)
        recent = values[-self.window_days * 24 :]
        age_weeks = np.arange(len(recent))[::-1] // (7 * 24)
        tw = 1.0 / (1.0 + age_weeks)
        surface = self._weights @ (tw @ recent)
        total = surface.sum()
        shares = surface / total if total > 0 else np.full(len(surface), 1.0 / len(surface))
        rate = values[-28 * 24 :].sum(axis=1).mean()
        prof = hour_of_week_profile(values, history.hours)
        how = hour_of_week(future_hours(history, horizon))
        return prof[how][:, None] * (rate * shares)[None, :]

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "bandwidth_m": self.bandwidth_m,
            "window_days": self.window_days,
        }
