"""Risk tables (:mod:`patrol_io.risk_tables`) as dense arrays the environment indexes fast.

``edge_risk`` (edge_id, hour_start tz-aware local, risk) is the expected
severity-weighted incidents on an edge in that hour; ``zone_risk`` the same per
zone (for the `paper` observation). Tables that name unknown edges, or don't
cover an episode's hours, are refused with a message that says what to do.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from patrol_io.risk_tables import (
    KEYS,
    RiskTableError,
    hourly_table,
    read_risk_table,
    write_risk_table,
)
from patrol_io.scenario_file import read_scenario_file, risk_table_paths


@dataclass
class HourlyRisk:
    """risk[h, k] for hour h (sorted, hourly, UTC epoch seconds in ``hours``) and key k."""

    keys: list[str]
    hours: np.ndarray  # int64 epoch seconds of hour starts, sorted, unique
    risk: np.ndarray  # [H, K] float32
    path: Path

    @classmethod
    def from_parquet(
        cls, path: Path, key: str, *, known: dict[str, int] | None = None
    ) -> HourlyRisk:
        """``edge_risk`` (``key`` edge_id) or ``zone_risk`` (zone_id); ``known`` maps allowed keys."""
        kind = next(k for k in ("edge_risk", "zone_risk") if KEYS[k] == key)
        df = read_risk_table(kind, path)
        # whatever the stored unit (ns, us, ms), as epoch seconds
        epoch = pd.DatetimeIndex(df["hour_start"]).tz_convert("UTC").as_unit("s").asi8
        if known is not None:
            # factorised once: the table has a row per (hour, key), a mapping per row costs
            # seconds on a real city (11 s of an env's start on seattle-downtown)
            codes, uniq = pd.factorize(df[key])
            uniq = [str(u) for u in uniq]
            unknown = [u for u in uniq if u not in known]
            if unknown:
                msg = (
                    f"{path}: {len(unknown)} {key}s are not drivable edges of the scenario's net "
                    f"(e.g. {', '.join(map(str, unknown[:5]))}); rebuild the risk tables for this network"
                )
                raise RiskTableError(msg)
            keys = list(known)
            col = np.array([known[u] for u in uniq], dtype=np.int64)[codes]
        else:
            cat = pd.Categorical(df[key].astype(str))
            keys = [str(c) for c in cat.categories]
            col = cat.codes.astype(np.int64)
        hours, row = np.unique(epoch, return_inverse=True)
        # summed per (hour, key): an edge listed under two zones adds up
        flat = np.bincount(
            row * len(keys) + col, weights=df["risk"].to_numpy(), minlength=len(hours) * len(keys)
        )
        risk = flat.reshape(len(hours), len(keys)).astype(np.float32)
        return cls(keys=keys, hours=hours, risk=risk, path=path)

    def hour_rows(self, start_epoch: int, n_hours: int, *, what: str) -> np.ndarray:
        """Row index of each of ``n_hours`` consecutive hours from ``start_epoch``; refuse gaps."""
        want = start_epoch + 3600 * np.arange(n_hours, dtype=np.int64)
        pos = np.searchsorted(self.hours, want)
        pos_c = np.clip(pos, 0, len(self.hours) - 1)
        ok = self.hours[pos_c] == want
        if not ok.all():
            first, last = _fmt(self.hours[0]), _fmt(self.hours[-1])
            miss = _fmt(int(want[~ok][0]))
            msg = (
                f"{self.path}: no risk for {what} (first missing hour {miss} UTC); the table covers "
                f"{first} … {last} UTC. Export risk for these dates (`patrol forecast export`) or "
                "pick episode dates inside the table"
            )
            raise RiskTableError(msg)
        return pos_c


def _fmt(epoch: int) -> str:
    return dt.datetime.fromtimestamp(int(epoch), dt.UTC).strftime("%Y-%m-%d %H:%M")


def write_uniform_edge_risk(
    scenario_dir: str | Path, date: str, *, hours: int = 48, risk: float = 0.01
) -> Path:
    """A flat ``edge_risk`` table over ``hours`` from local midnight of ``date``.

    For running episodes on a scenario whose risk stage has not run (benches,
    network tests): every drivable edge gets the same risk.
    """
    from patrol_sim.network import RoadNetwork

    folder = Path(scenario_dir)
    doc = read_scenario_file(folder)
    road = RoadNetwork.load(folder / doc["net"])
    index = pd.date_range(pd.Timestamp(date), periods=hours, freq="h", tz=doc["timezone"])
    ids = np.array(list(road.index), dtype=object)
    table = hourly_table("edge_risk", ids, index, np.full((len(ids), len(index)), risk))
    return write_risk_table("edge_risk", table, risk_table_paths(folder, doc)["edge_risk"])
