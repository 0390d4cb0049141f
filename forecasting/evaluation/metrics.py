"""Forecast metrics: errors, Poisson deviance, hit rate and PAI at a coverage.

Hit rate at coverage ``c``: flag places in order of predicted risk *density*
(risk ÷ area, or ÷ road length) until a share ``c`` of the total area is
flagged, then count the share of actual crime that fell in the flagged places.
The place on the boundary is flagged fractionally (its crime counted in
proportion to the part of its area inside the budget), so the flagged area is
exactly ``c`` and results do not jump with zone size. PAI = hit rate ÷ ``c``
(Chainey, Tompson & Uhlig 2008). Ties in predicted density are broken by
place order (stable sort), so a constant forecast flags the first places.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

COVERAGES: tuple[float, ...] = (0.01, 0.05, 0.10)


def mae(pred: np.ndarray, actual: np.ndarray) -> float:
    return float(np.mean(np.abs(np.asarray(pred, float) - np.asarray(actual, float))))


def rmse(pred: np.ndarray, actual: np.ndarray) -> float:
    diff = np.asarray(pred, float) - np.asarray(actual, float)
    return float(np.sqrt(np.mean(diff**2)))


def poisson_deviance(pred: np.ndarray, actual: np.ndarray, *, floor: float = 1e-6) -> float:
    """Mean Poisson deviance 2·(y·log(y/μ) − (y − μ)); μ is floored so 0-forecasts stay finite."""
    mu = np.maximum(np.asarray(pred, float), floor)
    y = np.asarray(actual, float)
    term = np.where(y > 0, y * np.log(np.where(y > 0, y, 1.0) / mu), 0.0)
    return float(np.mean(2.0 * (term - (y - mu))))


def hit_rate(
    pred: np.ndarray,
    actual: np.ndarray,
    size: np.ndarray | None = None,
    *,
    coverage: float,
) -> float:
    """Share of ``actual`` caught by flagging ``coverage`` of the total ``size``.

    ``pred`` and ``actual`` are per place (1-D, same order); ``size`` is each
    place's area or length (all ones when None). Returns NaN when nothing
    happened (no actual crime to catch).
    """
    pred = np.asarray(pred, float).ravel()
    actual = np.asarray(actual, float).ravel()
    size = np.ones_like(pred) if size is None else np.asarray(size, float).ravel()
    if not (pred.shape == actual.shape == size.shape):
        msg = f"hit_rate: pred {pred.shape}, actual {actual.shape}, size {size.shape} differ"
        raise ValueError(msg)
    if not 0.0 < coverage <= 1.0:
        msg = f"hit_rate: coverage {coverage} must be in (0, 1]"
        raise ValueError(msg)
    total = actual.sum()
    if total <= 0:
        return float("nan")
    density = pred / np.where(size > 0, size, np.inf)
    order = np.argsort(-density, kind="stable")
    s, a = size[order], actual[order]
    budget = coverage * size.sum()
    before = np.concatenate([[0.0], np.cumsum(s)[:-1]])  # area flagged before each place
    frac = np.clip((budget - before) / np.where(s > 0, s, np.inf), 0.0, 1.0)
    return float((frac * a).sum() / total)


def coverage_curve(
    pred: np.ndarray,
    actual: np.ndarray,
    size: np.ndarray | None = None,
    *,
    coverages: Sequence[float],
) -> np.ndarray:
    """Hit rate at each coverage (for the hit-rate/PAI-vs-coverage plots)."""
    return np.array([hit_rate(pred, actual, size, coverage=c) for c in coverages])


def daily_ranking_scores(
    pred: np.ndarray,
    actual: np.ndarray,
    size: np.ndarray | None = None,
    *,
    coverages: Sequence[float] = COVERAGES,
) -> dict[str, float]:
    """Hit rate and PAI pooled over days: pred/actual are ``[D, Z]`` (per-day totals).

    Each day flags its own places; the hit rate is the crime caught over all
    days ÷ all crime (days weighted by their crime), which is how a daily
    deployment would be judged.
    """
    pred = np.asarray(pred, float)
    actual = np.asarray(actual, float)
    out: dict[str, float] = {}
    day_totals = actual.sum(axis=1)
    for c in coverages:
        caught = 0.0
        for d in range(pred.shape[0]):
            if day_totals[d] > 0:
                caught += hit_rate(pred[d], actual[d], size, coverage=c) * day_totals[d]
        hr = caught / day_totals.sum() if day_totals.sum() > 0 else float("nan")
        pct = round(c * 100)
        out[f"hit_rate@{pct}%"] = float(hr)
        out[f"pai@{pct}%"] = float(hr / c)
    return out
