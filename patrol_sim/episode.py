"""An episode's record: the shift's clock and risk, the edges entered, incidents, metrics.

:class:`EpisodeRecord` is mixed into :class:`patrol_sim.env.PatrolEnv`: it
holds what an episode books as the patrol drives — idleness, risk covered,
visits, interceptions, the trajectory, the counters of ``stats`` — and turns
them into the episode's metrics (docs/environment.md, "Metrics").
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from patrol_io.shifts import SHIFTS
from patrol_sim.env_config import EnvConfig
from patrol_sim.idleness import IdlenessTracker
from patrol_sim.incidents import (
    EpisodeIncidents,
    InterceptionTracker,
    replay_from_file,
    sample_from_risk,
)
from patrol_sim.modes import Mode
from patrol_sim.network import RoadNetwork
from patrol_sim.reward import StepAccount, coverage
from patrol_sim.risk import HourlyRisk
from patrol_sim.scenario import Scenario


class ShiftClock(NamedTuple):
    """A shift on a date: SUMO time is seconds since local midnight (DST-correct)."""

    midnight: pd.Timestamp  # local midnight of the date
    t0: float  # the shift's start, SUMO time
    t_end: float  # its end (wall-clock shift hours)
    epoch0: int  # its start, Unix seconds (the risk tables' hours)


def shift_clock(date: dt.date, shift: str, timezone: str) -> ShiftClock:
    """When ``shift`` on ``date`` starts and ends, in SUMO time and in Unix time."""
    midnight = pd.Timestamp(date).tz_localize(timezone)
    h0, h1 = SHIFTS[shift]
    start_local = midnight.replace(hour=h0)
    if h1 >= 24:
        nxt = pd.Timestamp(date + dt.timedelta(days=1)).tz_localize(timezone)
        end_local = nxt.replace(hour=h1 - 24)
    else:
        end_local = midnight.replace(hour=h1)
    t0 = float((start_local - midnight).total_seconds())
    t_end = float((end_local - midnight).total_seconds())
    return ShiftClock(midnight, t0, t_end, int(start_local.tz_convert("UTC").timestamp()))


def new_stats() -> dict[str, Any]:
    """An episode's counters, all zero (docs/environment.md, "Metrics")."""
    return {
        "km": 0.0,
        "fuel_l": 0.0,
        "refuels": 0,
        "risk_covered": 0.0,
        "scored_risk_covered": 0.0,
        "intercepted": 0,
        "intercepted_severity": 0.0,
        "invalid_actions": 0,
        "teleports": 0,
        "reinsertions": 0,
        "short_edges_crossed": 0,
        "stuck_events": 0,
        "decisions": 0,
        "dwells": 0,
        "scans": 0,
        "reward": 0.0,
        "first_hotspot_s": None,
    }


class EpisodeRecord:
    """What an episode books and reports (a mixin of PatrolEnv)."""

    cfg: EnvConfig
    scenario: Scenario
    road: RoadNetwork
    edge_risk: HourlyRisk
    score_risk: HourlyRisk | None
    traffic: str
    tank_l: float
    mode: Mode
    t: float
    cur: int
    fuel_l: float
    date: dt.date
    shift: str
    start_edge: str
    sumo_seed: int

    # ------------------------------------------------------------ the shift
    def _begin_shift(self, date: dt.date, shift: str) -> int:
        """The shift's clock, its hourly risk and its top edges; returns its first hour (epoch s)."""
        sc = self.scenario
        self.midnight, self.t0, self.t_end, epoch0 = shift_clock(date, shift, sc.timezone)
        if self.t_end > sc.demand_end_s and self.traffic == "micro":
            raise ValueError(
                f"{sc.root}: demand ends at {sc.demand_end_s} s, before the shift's end"
            )
        self.n_hours = int(np.ceil((self.t_end - self.t0) / 3600))
        self.shift_what = f"the {shift} shift of {date.isoformat()}"
        rows = self.edge_risk.hour_rows(epoch0, self.n_hours, what=self.shift_what)
        self.risk_hours = self.edge_risk.risk[rows]  # [H, E]
        self.score_hours = (  # what scored_risk_covered measures: the policy never reads it
            self.score_risk.risk[
                self.score_risk.hour_rows(epoch0, self.n_hours, what=self.shift_what)
            ]
            if self.score_risk is not None
            else self.risk_hours
        )
        mean_risk = self.risk_hours.mean(axis=0)
        n_top = max(1, int(round(self.cfg.top_risk_share * self.road.n_edges)))
        self.top_edges = np.argsort(-mean_risk, kind="stable")[:n_top]
        self._is_top = np.zeros(self.road.n_edges, dtype=bool)
        self._is_top[self.top_edges] = True
        return epoch0

    def _begin_record(self, rng: np.random.Generator, epoch0: int, start_edge: str) -> None:
        """The episode's state at the shift's start: full tank, nothing visited, no counts."""
        self.t = self.t0
        self.step_len = float(self.scenario.sim.get("step_length", 1.0))
        self.fuel_l = self.tank_l
        self.mode = Mode.DRIVE
        self.stop_until = 0.0
        self.scan = False
        self.cur = self.road.index[start_edge]
        self.cur_entry_idle = 0.0
        self.idle = IdlenessTracker(self.road.n_edges, self.t0)
        self.incidents = self._episode_incidents(rng, epoch0)
        self.tracker = InterceptionTracker(self.incidents, self.cfg.intercept_window_s)
        self._next_incident_t = float(self.incidents.t[0]) if self.incidents.n else np.inf
        self.stats = new_stats()
        self._last_odo = 0.0
        self._x = self._y = 0.0
        self._traj: list[tuple[float, float, float]] = []
        self._next_record = self.t0
        self.visits: list[tuple[float, int]] = []
        self._stopped_since: float | None = None
        self._dwell_started = self.t0

    def _episode_incidents(self, rng: np.random.Generator, epoch0: int) -> EpisodeIncidents:
        mode = self.cfg.incidents
        file = Path(self.cfg.incidents_file) if self.cfg.incidents_file else self.scenario.incidents
        if mode == "auto":
            mode = "replay" if file is not None else "sample"
        if mode == "none":
            empty = np.zeros(0)
            return EpisodeIncidents(empty, empty, empty, empty, np.zeros(0, dtype=np.int64))
        if mode == "replay":
            if file is None or not file.exists():
                msg = (
                    "incident replay needs an incidents file (the scenario's 'incidents' or "
                    f"EnvConfig.incidents_file); got {file}"
                )
                raise ValueError(msg)
            return replay_from_file(
                file,
                start_utc=self.midnight.tz_convert("UTC"),
                t_from=self.t0,
                t_to=self.t_end,
                lonlat_to_xy=self.road.lonlat_to_xy,
            )
        if mode == "sample":
            return sample_from_risk(rng, self.risk_hours, self.t0, self.road.shapes)
        raise ValueError(f"incidents must be auto, replay, sample or none, not {mode!r}")

    # ------------------------------------------------------------- booking
    def hour_index(self) -> int:
        return min(int((self.t - self.t0) // 3600), len(self.risk_hours) - 1)

    def _enter_edge(self, j: int, acct: StepAccount) -> None:
        idle = self.idle.visit(j, self.t)
        self.cur_entry_idle = idle
        h = self.hour_index()
        risk = float(self.risk_hours[h, j])
        before = acct.covered
        acct.traversal(self.cfg.reward, risk, idle)
        self.stats["risk_covered"] += float(acct.covered - before)
        self.stats["scored_risk_covered"] += coverage(
            self.cfg.reward, float(self.score_hours[h, j]), idle
        )
        self.visits.append((self.t, j))
        if self.stats["first_hotspot_s"] is None and self._is_top[j]:
            self.stats["first_hotspot_s"] = self.t - self.t0

    def _finish_dwell(self, acct: StepAccount) -> None:
        """Credit the risk watched while dwelling; the block counts as patrolled."""
        if self.mode != Mode.DWELLING:
            return
        # ρ of each hour the dwell spans, for the part of the dwell in it (hours from t0)
        watched, scored, a, last = 0.0, 0.0, self._dwell_started, len(self.risk_hours) - 1
        while a < self.t:
            h = min(int((a - self.t0) // 3600), last)
            b = self.t if h == last else min(self.t, self.t0 + 3600.0 * (h + 1))
            watched += float(self.risk_hours[h, self.cur]) * (b - a) / 3600.0
            scored += float(self.score_hours[h, self.cur]) * (b - a) / 3600.0
            a = b
        acct.covered += watched
        self.stats["risk_covered"] += float(watched)
        self.stats["scored_risk_covered"] += scored
        self.idle.visit(self.cur, self.t)
        self._dwell_started = self.t

    def _intercept(self, acct: StepAccount, x: float, y: float) -> None:
        radius = self.cfg.scan_radius_m if self.scan else self.cfg.intercept_radius_m
        gained = self.tracker.update(self.t, x, y, radius)
        nxt = self.tracker.next
        self._next_incident_t = float(self.incidents.t[nxt]) if nxt < self.incidents.n else np.inf
        if gained:
            acct.intercepted += gained
            self.stats["intercepted_severity"] += gained
            self.stats["intercepted"] = int(self.tracker.caught.sum())

    # ------------------------------------------------------------- results
    def episode_metrics(self) -> dict[str, Any]:
        """Operational metrics of the episode so far (docs/environment.md "Metrics")."""
        avg_idle, worst_idle = self.idle.summary(self.top_edges, self.t)
        s: dict[str, Any] = dict(self.stats)
        km = s["km"]
        s.update(
            date=self.date.isoformat(),
            shift=self.shift,
            start_edge=self.start_edge,
            sumo_seed=self.sumo_seed,
            sim_hours=(self.t - self.t0) / 3600.0,
            risk_covered_per_km=s["risk_covered"] / km if km > 0 else 0.0,
            idleness_top_avg_min=avg_idle / 60.0,
            idleness_top_worst_min=worst_idle / 60.0,
            incidents=int(self.incidents.n),
            intercepted=int(self.tracker.caught.sum()),
            first_hotspot_min=None if s["first_hotspot_s"] is None else s["first_hotspot_s"] / 60.0,
            ran_dry=bool(self.fuel_l <= 0.0),
        )
        del s["first_hotspot_s"]
        return s

    def edge_seconds(self) -> np.ndarray:
        """[E] seconds of the episode so far the patrol was booked on each edge.

        From each edge's entry (``visits``) to the next entry: a junction's internal
        lanes, a dwell, a refuel stop and a wait to be reinserted count to the edge the
        patrol is on; an edge crossed within one step gets 0 s. They sum to the time since
        the shift began (``sim_hours``): where the patrol spent its shift, for fairness. The
        step(s) SUMO takes to insert the patrol count to its start edge."""
        out = np.zeros(self.road.n_edges)
        if self.visits:
            times = np.fromiter((t for t, _ in self.visits), float, len(self.visits))
            times[0] = self.t0  # the first entry is booked once the insertion has stepped
            edges = np.fromiter((j for _, j in self.visits), np.int64, len(self.visits))
            np.add.at(out, edges, np.diff(np.append(times, self.t)))
        return out

    def trajectory(self) -> np.ndarray:
        """[N, 3] (sim time, x, y) in net coordinates, sampled every record_every_s."""
        return np.asarray(self._traj, dtype=float).reshape(-1, 3)
