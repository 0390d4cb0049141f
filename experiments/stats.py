"""The study's statistics: the paired t-test, bootstrap CIs, cross-city retention, the GPI.

- :func:`paired_t`: two policies on the same saved evaluation shifts (scipy's
  ``ttest_rel``): t, df, p, the mean difference with its CI and Cohen's d_z.
- :func:`bootstrap_ci`: a seeded percentile bootstrap of a statistic (scipy's ``bootstrap``).
- :func:`retention`: (R_transfer − R_random) ÷ (R_native − R_random), with a
  bootstrap CI that resamples training seeds and evaluation shifts, and the naive
  R_transfer ÷ R_native beside it.
- :func:`lorenz` and :func:`gini_policing_index`: zones sorted by patrol share ÷
  crime share, cumulative patrol against cumulative crime, GPI = 1 − 2·area
  (docs/experiments.md, "Statistics"); 0 when patrol is proportional to crime.
- :func:`gini`: the plain Gini of patrol time across zones or edges, crime aside.

Mean ± Student-t CI over seeds is ``agents.results.mean_ci``, reused here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from agents.results import mean_ci

__all__ = [
    "PairedTest",
    "Retention",
    "bootstrap_ci",
    "gini",
    "gini_policing_index",
    "lorenz",
    "mean_ci",
    "paired_t",
    "retention",
]


@dataclass(frozen=True)
class PairedTest:
    """``a − b`` over n paired shifts: the t-test and the size of the difference."""

    n: int
    t: float
    df: int
    p: float
    mean_diff: float
    ci: tuple[float, float]  # of the mean difference
    d_z: float  # Cohen's d_z: mean difference ÷ SD of the differences

    def line(self) -> str:
        """``t(9) = 18.27, p = 2e-08, Δ = 3.1 [2.7, 3.5], d_z = 5.8``, as papers write it."""
        return (f"t({self.df}) = {self.t:.2f}, p = {self.p:.2g}, Δ = {self.mean_diff:.3g} "
                f"[{self.ci[0]:.3g}, {self.ci[1]:.3g}], d_z = {self.d_z:.2f}")  # fmt: skip


def paired_t(a: np.ndarray | list[float], b: np.ndarray | list[float],
             level: float = 0.95) -> PairedTest:  # fmt: skip
    """Paired t-test of ``a`` against ``b`` (the same shifts, in the same order).

    Differences that are all equal have no spread: t and d_z are ±inf (p = 0) when they
    are not zero, and 0 (p = 1) when they are; scipy would answer nan."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        msg = (
            f"a paired t-test needs two equal-length series of ≥ 2 shifts, not {x.shape}, {y.shape}"
        )
        raise ValueError(msg)
    d = x - y
    mean, sd, n = float(d.mean()), float(d.std(ddof=1)), d.size
    if sd == 0.0:
        t = math.copysign(math.inf, mean) if mean else 0.0
        return PairedTest(n, t, n - 1, 0.0 if mean else 1.0, mean, (mean, mean), t)
    res = stats.ttest_rel(x, y)
    ci = res.confidence_interval(level)
    return PairedTest(n, float(res.statistic), int(res.df), float(res.pvalue), mean,
                      (float(ci.low), float(ci.high)), mean / sd)  # fmt: skip


def bootstrap_ci(
    values: np.ndarray | list[float],
    *,
    level: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """(mean, low, high): the mean and its seeded percentile-bootstrap CI."""
    a = np.asarray(values, dtype=float)
    if a.size < 2:
        m = float(a.mean())
        return m, m, m
    res = stats.bootstrap((a,), np.mean, confidence_level=level, n_resamples=n_resamples,
                          method="percentile", rng=np.random.default_rng(seed))  # fmt: skip
    return float(a.mean()), float(res.confidence_interval.low), float(res.confidence_interval.high)


@dataclass(frozen=True)
class Retention:
    """How much of a natively trained agent's margin over random a transferred one keeps."""

    retention: float  # (R_transfer − R_random) ÷ (R_native − R_random)
    ci: tuple[float, float]
    naive: float  # R_transfer ÷ R_native: misleads when rewards are negative or near random
    naive_ci: tuple[float, float]
    r_transfer: float
    r_native: float
    r_random: float


def _retention_of(t: np.ndarray, n: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Retention and naive ratio of means over every axis but the first (the resample)."""
    rt, rn, rr = (x.reshape(x.shape[0], -1).mean(1) for x in (t, n, r))
    with np.errstate(divide="ignore", invalid="ignore"):
        ret = np.where(rn != rr, (rt - rr) / (rn - rr), np.nan)
        naive = np.where(rn != 0, rt / rn, np.nan)
    return ret, naive


def retention(
    transfer: np.ndarray,
    native: np.ndarray,
    random: np.ndarray,
    *,
    level: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Retention:
    """Retention on the target city's evaluation shifts.

    ``transfer``: [transferred seeds × shifts] rewards of agents trained on the other city;
    ``native``: [native seeds × shifts] of agents trained on the target city; ``random``:
    [shifts] of the random heuristic; the shifts are the same saved ones (paired). The
    bootstrap resamples the seeds of each side and the shifts (one draw for all three),
    seeded: the same inputs give the same CI."""
    t, n, r = (np.asarray(x, dtype=float) for x in (transfer, native, random))
    if t.ndim != 2 or n.ndim != 2 or r.ndim != 1 or not (t.shape[1] == n.shape[1] == r.size):
        msg = (f"retention needs [seeds × shifts] transfer and native rewards and [shifts] random "
               f"rewards on the same shifts, not {t.shape}, {n.shape}, {r.shape}")  # fmt: skip
        raise ValueError(msg)
    ret, naive = _retention_of(t[None], n[None], r[None])
    rng = np.random.default_rng(seed)
    ts = rng.integers(t.shape[0], size=(n_resamples, t.shape[0], 1))
    ns = rng.integers(n.shape[0], size=(n_resamples, n.shape[0], 1))
    sh = rng.integers(r.size, size=(n_resamples, 1, r.size))
    b_ret, b_naive = _retention_of(t[ts, sh], n[ns, sh], r[sh[:, 0]])
    q = [50 * (1 - level), 50 * (1 + level)]
    ci, naive_ci = np.nanpercentile(b_ret, q), np.nanpercentile(b_naive, q)
    return Retention(float(ret[0]), (float(ci[0]), float(ci[1])), float(naive[0]),
                     (float(naive_ci[0]), float(naive_ci[1])),
                     float(t.mean()), float(n.mean()), float(r.mean()))  # fmt: skip


def lorenz(crime: np.ndarray | list[float],
           patrol: np.ndarray | list[float]) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The Lorenz curve (x: cumulative crime share, y: cumulative patrol share), from (0, 0).

    Zones are sorted by patrol share ÷ crime share, least patrolled for their crime first;
    a zone with patrol and no crime sorts last, one with neither adds nothing. Shares are
    normalised (time and counts may be passed as they are)."""
    c, p = np.asarray(crime, dtype=float), np.asarray(patrol, dtype=float)
    if c.shape != p.shape or c.ndim != 1 or (c < 0).any() or (p < 0).any():
        raise ValueError(f"crime and patrol must be equal-length non-negative shares, not {c}, {p}")
    if c.sum() <= 0 or p.sum() <= 0:
        raise ValueError("a Lorenz curve needs some crime and some patrol time")
    c, p = c / c.sum(), p / p.sum()
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(c > 0, p / np.where(c > 0, c, 1), np.where(p > 0, np.inf, 0.0))
    order = np.argsort(ratio, kind="stable")
    x = np.concatenate([[0.0], np.cumsum(c[order])])
    y = np.concatenate([[0.0], np.cumsum(p[order])])
    return x, y


def gini_policing_index(crime: np.ndarray | list[float], patrol: np.ndarray | list[float]) -> float:
    """GPI = 1 − 2·(area under the Lorenz curve): 0 when patrol follows crime, towards 1
    when the patrol's time goes where little crime is."""
    x, y = lorenz(crime, patrol)
    return float(1.0 - 2.0 * np.trapezoid(y, x))


def gini(values: np.ndarray | list[float]) -> float:
    """The plain Gini coefficient of non-negative amounts (patrol time per zone or per edge):
    mean absolute difference ÷ twice the mean, Σ|xᵢ − xⱼ| ÷ (2 n² x̄). 0 when every unit gets
    the same, (n − 1) ÷ n when one gets everything. It ignores crime: the other reading of
    "Gini policing index" (docs/experiments.md, "Fairness")."""
    x = np.sort(np.asarray(values, dtype=float))
    if x.ndim != 1 or x.size == 0 or (x < 0).any() or x.sum() <= 0:
        raise ValueError(f"a Gini needs non-negative amounts, not all zero, not {x}")
    n = x.size
    # Σ_i Σ_j |x_i − x_j| = 2 Σ_i (2i − n − 1) x_(i), i = 1…n over the sorted amounts
    return float(np.sum((2 * np.arange(1, n + 1) - n - 1) * x) / (n * x.sum()))
