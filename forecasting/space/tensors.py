"""Zone × hour arrays for the forecaster (the crime-data stage writes them).

``HourlyTensor`` is the contract between the data stage and the models:
hourly bins in local time, zones in a fixed order, sparse zone adjacency.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.sparse as sp


@dataclass
class HourlyTensor:
    zone_ids: list[str]  # length Z, fixed order
    hours: pd.DatetimeIndex  # length T, hourly, tz-aware local (hour_start)
    counts: np.ndarray  # [T, Z] float32, incidents per zone-hour
    severity: np.ndarray  # [T, Z] float32, severity-weighted counts
    adjacency: sp.csr_matrix  # [Z, Z] symmetric 0/1, no self loops
    by_category: dict[str, np.ndarray] = field(default_factory=dict)  # name -> [T, Z]
    zone_area_km2: np.ndarray | None = None  # [Z]
    zone_lat: np.ndarray | None = None  # [Z] centroid
    zone_lon: np.ndarray | None = None  # [Z]
    calendar: pd.DataFrame | None = None  # [T, F] calendar features (see calendar_features)

    def __post_init__(self) -> None:
        t, z = len(self.hours), len(self.zone_ids)
        for name, arr in [("counts", self.counts), ("severity", self.severity)]:
            if arr.shape != (t, z):
                msg = f"{name} has shape {arr.shape}, expected (T={t}, Z={z})"
                raise ValueError(msg)
        if self.adjacency.shape != (z, z):
            msg = f"adjacency has shape {self.adjacency.shape}, expected ({z}, {z})"
            raise ValueError(msg)

    @property
    def n_zones(self) -> int:
        return len(self.zone_ids)

    def slice_hours(self, start: pd.Timestamp, end: pd.Timestamp) -> HourlyTensor:
        """Hours in [start, end)."""
        mask = (self.hours >= start) & (self.hours < end)
        idx = np.flatnonzero(mask)
        return HourlyTensor(
            zone_ids=self.zone_ids,
            hours=self.hours[idx],
            counts=self.counts[idx],
            severity=self.severity[idx],
            adjacency=self.adjacency,
            by_category={k: v[idx] for k, v in self.by_category.items()},
            zone_area_km2=self.zone_area_km2,
            zone_lat=self.zone_lat,
            zone_lon=self.zone_lon,
            calendar=None
            if self.calendar is None
            else self.calendar.iloc[idx].reset_index(drop=True),
        )

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        adj = self.adjacency.tocoo()
        extra = {f"cat__{k}": v for k, v in self.by_category.items()}
        opt = {
            k: v
            for k, v in {
                "zone_area_km2": self.zone_area_km2,
                "zone_lat": self.zone_lat,
                "zone_lon": self.zone_lon,
            }.items()
            if v is not None
        }
        if self.calendar is not None:
            extra.update({f"cal__{k}": self.calendar[k].to_numpy() for k in self.calendar.columns})
        arrays: dict[str, np.ndarray] = {
            "zone_ids": np.array(self.zone_ids, dtype=str),
            "hours_utc_ns": self.hours.tz_convert("UTC").as_unit("ns").asi8,  # ns whatever the unit
            "tz": np.array(str(self.hours.tz)),
            "counts": self.counts,
            "severity": self.severity,
            "adj_row": adj.row,
            "adj_col": adj.col,
            **opt,
            **extra,
        }
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
        return path

    @classmethod
    def load(cls, path: str | Path) -> HourlyTensor:
        with np.load(path, allow_pickle=False) as d:
            zone_ids = [str(z) for z in d["zone_ids"]]
            z = len(zone_ids)
            hours = (
                pd.DatetimeIndex(d["hours_utc_ns"].astype("datetime64[ns]"))
                .tz_localize("UTC")
                .tz_convert(str(d["tz"]))
            )
            adj = sp.coo_matrix(
                (np.ones(len(d["adj_row"]), dtype=np.float32), (d["adj_row"], d["adj_col"])),
                shape=(z, z),
            ).tocsr()
            cats = {k[5:]: d[k] for k in d.files if k.startswith("cat__")}
            cal_keys = [k for k in d.files if k.startswith("cal__")]
            calendar = pd.DataFrame({k[5:]: d[k] for k in cal_keys}) if cal_keys else None
            return cls(
                zone_ids=zone_ids,
                hours=hours,
                counts=d["counts"],
                severity=d["severity"],
                adjacency=adj,
                by_category=cats,
                zone_area_km2=d["zone_area_km2"] if "zone_area_km2" in d.files else None,
                zone_lat=d["zone_lat"] if "zone_lat" in d.files else None,
                zone_lon=d["zone_lon"] if "zone_lon" in d.files else None,
                calendar=calendar,
            )


def calendar_features(hours: pd.DatetimeIndex) -> pd.DataFrame:
    """Calendar encodings of local hour starts: cyclic hour/weekday/year, weekend, US holidays.

    Deterministic functions of the date alone, so nothing is fitted (no leakage).
    """
    from pandas.tseries.holiday import USFederalHolidayCalendar

    h = hours.hour.to_numpy()
    dow = hours.day_of_week.to_numpy()
    doy = hours.day_of_year.to_numpy() - 1
    days = pd.DatetimeIndex(hours.tz_localize(None).normalize())
    hol = USFederalHolidayCalendar().holidays(start=days.min(), end=days.max()) if len(days) else []
    two_pi = 2 * np.pi
    feats = {
        "hour_sin": np.sin(two_pi * h / 24),
        "hour_cos": np.cos(two_pi * h / 24),
        "dow_sin": np.sin(two_pi * dow / 7),
        "dow_cos": np.cos(two_pi * dow / 7),
        "doy_sin": np.sin(two_pi * doy / 365.25),
        "doy_cos": np.cos(two_pi * doy / 365.25),
        "is_weekend": (dow >= 5).astype(float),
        "is_holiday": days.isin(hol).astype(float),
        "hour": h.astype(float),
        "weekday": dow.astype(float),
    }
    return pd.DataFrame({k: np.asarray(v, dtype=np.float32) for k, v in feats.items()})
