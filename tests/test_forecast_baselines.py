"""Baselines behind one interface; nothing they learn or use comes from after the origin."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from testkit import grid_tensor

from forecasting.models.baselines import (
    HourOfWeekAverage,
    LongTermCounts,
    ProspectiveHotspot,
    RecentCounts,
    StaticKDE,
    history_view,
)
from forecasting.models.mohler import MohlerGrid
from forecasting.models.train import STGCNForecaster, TrainConfig


def _tensor(days: int = 90, seed: int = 0):
    rng = np.random.default_rng(seed)
    z = 16
    rate = rng.gamma(0.5, 0.02, size=z)
    counts = rng.poisson(rate, size=(24 * days, z)).astype(np.float32)
    sev = counts * rng.uniform(1, 5, size=counts.shape).astype(np.float32)
    return grid_tensor(counts, n_cols=4, severity=sev)


def _models():
    return [
        LongTermCounts(),
        RecentCounts(),
        HourOfWeekAverage(),
        StaticKDE(bandwidths_m=(100.0, 400.0), validation_days=14),
        ProspectiveHotspot(),
        MohlerGrid(),
        STGCNForecaster(
            model={"temporal_channels": 4, "spatial_channels": 2, "input_steps": 7, "blocks": 1},
            train=TrainConfig(epochs=2, validation_days=10),
        ),
    ]


def _poisoned(tensor, start: int):
    """The same tensor with absurd counts from hour ``start`` on (a copy, views share it)."""
    out = _tensor()
    out.counts[start:] = 1000.0
    out.severity[start:] = 5000.0
    for v in out.by_category.values():
        v[start:] = 1000.0
    return out


def _incidents(tensor) -> pd.DataFrame:
    """The incidents behind a tensor's counts: each at its zone's centroid, mid-hour, all months.

    The whole table, as the evaluation hands it to ``fit``: a model must drop what lies
    outside the training months itself.
    """
    hour, zone = np.nonzero(tensor.counts)
    reps = tensor.counts[hour, zone].astype(np.int64)
    hour, zone = np.repeat(hour, reps), np.repeat(zone, reps)
    sev = (tensor.severity[hour, zone] / tensor.counts[hour, zone]).astype(float)
    return pd.DataFrame(
        {
            "time": tensor.hours[hour].tz_convert("UTC") + pd.Timedelta(minutes=30),
            "lat": np.asarray(tensor.zone_lat)[zone],
            "lon": np.asarray(tensor.zone_lon)[zone],
            "severity": sev,
        }
    )


def _poisoned_incidents(tensor, incidents: pd.DataFrame, start: int) -> pd.DataFrame:
    """The table with every incident from hour ``start`` on moved to zone 0, absurdly severe.

    Zone 0 is a corner of the grid, inside the KDE's raster: read, these move every share.
    """
    cut = tensor.hours[start].tz_convert("UTC")
    later = incidents["time"] >= cut
    out = incidents.copy()
    out.loc[later, ["lat", "lon"]] = (float(tensor.zone_lat[0]), float(tensor.zone_lon[0]))
    out.loc[later, "severity"] = 5000.0
    return out


def assert_no_leak(make_model) -> None:
    """Fit on the training months, predict at an origin; then make everything later absurd.

    The histories a model gets are views that end at the cut, but their arrays are the
    whole tensor's (``.base``), so a model that reads past the cut sees the poison and
    its forecast moves: fitting must not read after ``train_end``, predicting not after
    the origin. ``fit`` also gets the incidents table of every month (the KDE reads
    it); poisoning its rows after ``train_end`` must not move the forecast either.
    """
    tensor = _tensor()
    incidents = _incidents(tensor)
    midnights = np.flatnonzero(tensor.hours.hour == 0)
    train_end, origin = midnights[60], midnights[75]
    model = make_model()
    model.fit(history_view(tensor, train_end), incidents=incidents)
    before = model.predict(history_view(tensor, origin))
    assert before.shape == (24, tensor.n_zones) and np.all(before >= 0)
    after = model.predict(history_view(_poisoned(tensor, origin), origin))
    np.testing.assert_array_equal(before, after)  # predicting read nothing after the origin
    refit = make_model()
    refit.fit(
        history_view(_poisoned(tensor, train_end), train_end),
        incidents=_poisoned_incidents(tensor, incidents, train_end),
    )
    # fitting read nothing after the training months
    np.testing.assert_allclose(refit.predict(history_view(tensor, origin)), before, rtol=1e-5)


@pytest.mark.parametrize("index", range(len(_models())), ids=[m.name for m in _models()])
def test_no_leak_from_after_the_origin(index: int) -> None:
    assert_no_leak(lambda: _models()[index])


class _PeeksWhenPredicting(RecentCounts):
    """Leaks: forecasts the day after the origin from the array behind the history view."""

    def predict(self, history, *, horizon: int = 24):
        whole = history.counts.base if history.counts.base is not None else history.counts
        n = len(history.hours)
        return np.asarray(whole[n : n + horizon], dtype=float)


class _PeeksWhenFitting(LongTermCounts):
    """Leaks: scales its forecast by the mean of the months after training."""

    def fit(self, train, *, incidents=None):
        whole = train.counts.base if train.counts.base is not None else train.counts
        self.scale = 1.0 + float(whole[len(train.hours) :].mean())
        return self

    def predict(self, history, *, horizon: int = 24):
        return self.scale * super().predict(history, horizon=horizon)


class _KDEReadsOtherMonths(StaticKDE):
    """Leaks: counts the incidents before and after training as if in its first or last hour."""

    def fit(self, train, *, incidents=None):
        first = train.hours[0].tz_convert("UTC")
        last = train.hours[-1].tz_convert("UTC") + pd.Timedelta(minutes=30)
        if incidents is not None:
            incidents = incidents.assign(time=incidents["time"].clip(lower=first, upper=last))
        return super().fit(train, incidents=incidents)


def _leaky_kde() -> StaticKDE:
    return _KDEReadsOtherMonths(bandwidths_m=(100.0, 400.0), validation_days=14)


@pytest.mark.parametrize("leaky", [_PeeksWhenPredicting, _PeeksWhenFitting, _leaky_kde])
def test_the_leak_check_catches_a_leaking_forecaster(leaky) -> None:
    with pytest.raises(AssertionError):
        assert_no_leak(leaky)


def test_kde_ignores_incidents_outside_the_training_months_and_prefers_small_bandwidths() -> None:
    """Crime repeats at a few exact points (block centroids): a small bandwidth must win."""
    rng = np.random.default_rng(2)
    base = _tensor(days=120)
    lat0, lon0 = float(base.zone_lat.mean()), float(base.zone_lon.mean())
    spots = np.column_stack([lat0 + rng.normal(0, 0.004, 12), lon0 + rng.normal(0, 0.004, 12)])
    n = 3000
    times = base.hours[0] + pd.to_timedelta(rng.uniform(0, 120 * 24, n), unit="h")
    pick = rng.integers(0, 12, n)
    inc = pd.DataFrame(
        {"time": times, "lat": spots[pick, 0], "lon": spots[pick, 1], "severity": 1.0}
    )
    # put the same incidents into the tensor's zones so validation scores them
    from scipy.spatial import cKDTree

    zone = cKDTree(np.column_stack([base.zone_lat, base.zone_lon])).query(spots[pick])[1]
    hour = base.hours.get_indexer(times.floor("h"))
    counts = np.zeros_like(base.counts)
    np.add.at(counts, (hour, zone), 1.0)
    tensor = grid_tensor(counts, n_cols=4)
    midnights = np.flatnonzero(tensor.hours.hour == 0)
    train = history_view(tensor, midnights[100])
    kde = StaticKDE(bandwidths_m=(50.0, 200.0, 1600.0), validation_days=20).fit(
        train, incidents=inc
    )
    assert kde.bandwidth_m in (50.0, 200.0)
    assert kde.validation_pai5[kde.bandwidth_m] > kde.validation_pai5[1600.0]
    assert kde.shares is not None and kde.shares.sum() == pytest.approx(1.0)
    # the same incidents a year later and a year earlier, all in the far corner zone 15
    # (on the raster, where the training spots put little mass): ignored
    corner = {"lat": float(base.zone_lat[15]), "lon": float(base.zone_lon[15])}
    year = pd.Timedelta(days=365)
    outside = pd.concat([inc.assign(time=inc["time"] + year), inc.assign(time=inc["time"] - year)])
    both = pd.concat([inc, outside.assign(**corner)], ignore_index=True)
    kde2 = StaticKDE(bandwidths_m=(50.0, 200.0, 1600.0), validation_days=20).fit(
        train, incidents=both
    )
    np.testing.assert_allclose(kde2.shares, kde.shares)
    # and where they lie a KDE that read them would move: the corner would take most mass
    assert kde.shares[15] < 0.05
    leaky = _KDEReadsOtherMonths(bandwidths_m=(50.0, 200.0, 1600.0), validation_days=20)
    assert leaky.fit(train, incidents=both).shares[15] > 0.5


def test_recent_counts_follow_a_shift_that_long_term_counts_miss() -> None:
    tensor = _tensor(days=120)
    tensor.counts[-24 * 28 :, 3] += 0.5
    tensor.severity[-24 * 28 :, 3] += 0.5
    recent = RecentCounts().fit(tensor).predict(tensor)
    long = LongTermCounts().fit(tensor).predict(tensor)
    assert recent.sum(axis=0).argmax() == 3
    assert recent[:, 3].sum() > 2 * long[:, 3].sum()


def test_prospective_hotspot_spreads_to_neighbours_and_fades_with_age() -> None:
    tensor = _tensor(days=70)
    tensor.counts[:] = 0
    tensor.severity[:] = 0
    tensor.severity[-5, 5] = 1.0  # an event a few hours ago in zone 5 (row 1, col 1)
    model = ProspectiveHotspot(bandwidth_m=600.0).fit(tensor)
    day = model.predict(tensor).sum(axis=0)
    assert day.argmax() == 5
    assert day[[1, 4, 6, 9]].min() > 0 and day[15] == 0  # neighbours yes, far corner no
    tensor.severity[-24 * 20, 10] = 1.0  # one more, 20 days (2 whole weeks) ago, in zone 10
    day2 = model.predict(tensor).sum(axis=0)
    assert day2[5] / day2[10] == pytest.approx(3.0)  # weights 1/(1+0) vs 1/(1+2)
