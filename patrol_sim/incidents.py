"""Incidents during an episode: replayed from held-out data or sampled from risk.

An incident is *intercepted* when the patrol passes within a radius of it
during a window after it occurs (both settings, both reported).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd


@dataclass
class EpisodeIncidents:
    t: np.ndarray  # [N] SUMO seconds, sorted
    x: np.ndarray
    y: np.ndarray
    severity: np.ndarray
    edge: np.ndarray  # [N] edge index or -1

    @property
    def n(self) -> int:
        return len(self.t)


def sample_from_risk(
    rng: np.random.Generator,
    risk_rows: np.ndarray,  # [H, E] edge risk for the shift's hours
    t0: float,
    shapes: list[np.ndarray],
) -> EpisodeIncidents:
    """Poisson counts per edge-hour with mean = risk (unit severity), uniform in time and along the edge."""
    counts = rng.poisson(np.maximum(risk_rows, 0.0))
    h_idx, e_idx = np.nonzero(counts)
    reps = counts[h_idx, e_idx]
    h_idx, e_idx = np.repeat(h_idx, reps), np.repeat(e_idx, reps)
    t = t0 + 3600.0 * (h_idx + rng.random(len(h_idx)))
    u = rng.random(len(e_idx))
    pts = np.array([_along(shapes[e], f) for e, f in zip(e_idx, u, strict=True)]).reshape(-1, 2)
    order = np.argsort(t, kind="stable")
    return EpisodeIncidents(
        t=t[order],
        x=pts[order, 0],
        y=pts[order, 1],
        severity=np.ones(len(t))[order],
        edge=e_idx[order].astype(np.int64),
    )


def replay_from_file(
    path: Path,
    *,
    start_utc: pd.Timestamp,
    t_from: float,
    t_to: float,
    lonlat_to_xy,
) -> EpisodeIncidents:
    """Incidents of the episode's hours from an incidents.parquet (time, lat, lon, severity)."""
    df = pd.read_parquet(path, columns=["time", "lat", "lon", "severity"])
    t = (df["time"].dt.tz_convert("UTC") - start_utc).dt.total_seconds().to_numpy()
    keep = (t >= t_from) & (t < t_to)
    df, t = df[keep], t[keep]
    x, y = lonlat_to_xy(df["lon"].to_numpy(), df["lat"].to_numpy())
    order = np.argsort(t, kind="stable")
    return EpisodeIncidents(
        t=t[order],
        x=np.asarray(x)[order],
        y=np.asarray(y)[order],
        severity=df["severity"].to_numpy(dtype=float)[order],
        edge=np.full(len(t), -1, dtype=np.int64),
    )


def _along(shape: np.ndarray, f: float) -> np.ndarray:
    seg = np.hypot(*np.diff(shape, axis=0).T)
    total = seg.sum()
    if total == 0:
        return shape[0]
    target = f * total
    cum = np.cumsum(seg)
    k = min(int(np.searchsorted(cum, target)), len(seg) - 1)
    before = cum[k] - seg[k]
    g = (target - before) / seg[k] if seg[k] > 0 else 0.0
    return shape[k] + g * (shape[k + 1] - shape[k])


class InterceptionTracker:
    """Which incidents are open (occurred, within window, not yet caught) and caught."""

    def __init__(self, inc: EpisodeIncidents, window_s: float) -> None:
        self.inc = inc
        self.window_s = window_s
        self.next = 0
        self.open: list[int] = []
        self.caught = np.zeros(inc.n, dtype=bool)
        self.caught_t = np.full(inc.n, np.nan)
        # Python floats (the same float64 values): update runs every step an incident is open
        self._t, self._x, self._y = inc.t.tolist(), inc.x.tolist(), inc.y.tolist()

    def update(self, t: float, x: float, y: float, radius: float) -> float:
        """Advance to time t with the patrol at (x, y); return severity intercepted now."""
        inc, ts, xs, ys = self.inc, self._t, self._x, self._y
        while self.next < len(ts) and ts[self.next] <= t:
            self.open.append(self.next)
            self.next += 1
        if not self.open:
            return 0.0
        gained = 0.0
        keep = []
        r2 = radius * radius
        for i in self.open:
            if t - ts[i] > self.window_s:
                continue  # expired
            dx, dy = xs[i] - x, ys[i] - y
            if dx * dx + dy * dy <= r2:
                self.caught[i] = True
                self.caught_t[i] = t
                gained += float(inc.severity[i])
            else:
                keep.append(i)
        self.open = keep
        return gained
