"""What the patrol does between decisions: drive, dwell, refuel — one handler per mode.

:class:`PatrolModes` is mixed into :class:`patrol_sim.env.PatrolEnv`: each SUMO
step, after the booking every mode shares, the env calls the handler of the
current :class:`Mode`, which returns None to go on or ``(terminated,
truncated)`` to end the macro step (a decision is due). The handlers read and
write the episode's state on the env; SUMO is reached through
:class:`patrol_sim.patrol_vehicle.PatrolVehicle`.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING, Any

from traci import constants as tc

from patrol_sim.env_config import EnvConfig
from patrol_sim.network import RoadNetwork
from patrol_sim.patrol_vehicle import STOPSTATE_PARKING_AREA, STOPSTATE_STOPPED, PatrolVehicle
from patrol_sim.replay_speeds import EdgeSpeeds
from patrol_sim.reward import StepAccount
from patrol_sim.scenario import Scenario
from patrol_sim.sumo_backend import SumoBackend


class Mode(IntEnum):
    """What the patrol is doing between decisions; each has its own per-step handler."""

    DRIVE = 0  # driving the chosen exit (or through one-exit junctions)
    DWELL_TRIP = 1  # braking to the dwell stop at the end of the block
    DWELLING = 2  # parked for dwell_s
    REFUEL_TRIP = 3  # on the fixed route to the nearest station
    REFUELING = 4  # parked at the station for refuel_time_s


class PatrolModes:
    """The per-mode step handlers and the moves between modes (a mixin of PatrolEnv)."""

    # the env's state the modes read and write
    cfg: EnvConfig
    scenario: Scenario
    road: RoadNetwork
    backend: SumoBackend
    vehicle: PatrolVehicle
    speeds: EdgeSpeeds
    stats: dict[str, Any]
    mode: Mode
    t: float
    t0: float
    step_len: float
    cur: int
    cur_entry_idle: float
    stop_until: float
    scan: bool
    fuel_l: float
    tank_l: float
    _stopped_since: float | None
    _dwell_started: float

    if TYPE_CHECKING:  # patrol_sim.episode.EpisodeRecord's, mixed in beside this one

        def _enter_edge(self, j: int, acct: StepAccount) -> None: ...
        def _finish_dwell(self, acct: StepAccount) -> None: ...

    # Per-mode step handlers: None to go on, or (terminated, truncated) to end the macro step.
    def _step_drive(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        if res[tc.VAR_SPEED] < 0.1:
            if self._stopped_since is None:
                self._stopped_since = self.t
            # the one step nearest 4 min (steps of 0.1 s never sum to exactly 240 s)
            elif abs(self.t - self._stopped_since - 240.0) < 0.5 * self.step_len:
                self.stats["stuck_events"] += 1
        else:
            self._stopped_since = None
        return self._on_road(road, acct)

    def _step_dwell_trip(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if res[tc.VAR_STOPSTATE] & STOPSTATE_STOPPED:
            self.mode = Mode.DWELLING
            self.stop_until = self.t + self.cfg.dwell_s
            self._dwell_started = self.t
        return self._on_road(road, acct)

    def _step_dwelling(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if self.t >= self.stop_until:
            self._finish_dwell(acct)
            self.cur_entry_idle = 0.0
            return False, False
        return self._on_road(road, acct)

    def _step_refuel_trip(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if res[tc.VAR_STOPSTATE] & STOPSTATE_PARKING_AREA:
            self.mode = Mode.REFUELING
            self.stop_until = self.t + self.cfg.refuel_time_s
        return self._on_road(road, acct)

    def _step_refueling(
        self, road: str, res: dict[int, Any], acct: StepAccount
    ) -> tuple[bool, bool] | None:
        self._stopped_since = None
        if self.t >= self.stop_until:
            self.fuel_l = self.tank_l
            self.stats["refuels"] += 1
            self.cur = self.road.index[road]
            return False, False
        return self._on_road(road, acct)

    def _on_road(self, road: str, acct: StepAccount) -> tuple[bool, bool] | None:
        """The patrol is on ``road``: a new edge is entered, and maybe a decision is due."""
        if road == self.road.ids[self.cur] or road[0] == ":":
            return None
        j = self.road.index[road]
        for e in self.vehicle.crossed(j):  # book the edges it crossed unseen
            self._enter_edge(e, acct)
            self.stats["short_edges_crossed"] += 1
        self.cur = j
        self._enter_edge(j, acct)
        due = self._decision_due_on_entry()
        if due is None:
            return True, False
        return (False, False) if due else None

    def _decision_due_on_entry(self) -> bool | None:
        """The patrol just entered ``self.cur``: is a decision due? None: it is stranded."""
        if self.mode == Mode.REFUEL_TRIP:
            return False  # the route to the station is fixed
        road = self.road.ids[self.cur]
        exits = self.road.succ[self.cur]
        if len(exits) == 1:  # no choice at this junction
            self.vehicle.route_next(self.cur, exits[0])
            return False
        if self._need_fuel():
            self._go_refuel(road)
            if self.mode == Mode.REFUEL_TRIP:
                return False
        if not exits:  # dead end without turnaround: take the quickest way back
            return False if self._reroute_from_dead_end(road) else None
        return True

    # ------------------------------------------------------------- the moves
    def _set_scan(self, scan: bool) -> None:
        if scan != self.scan:
            self.vehicle.set_max_speed(self.cfg.scan_speed if scan else self.vehicle.vmax)
            self.scan = scan
        if scan:
            self.stats["scans"] += 1

    def _drive_to(self, nxt: int) -> None:
        self.vehicle.route_next(self.cur, nxt)
        if self.mode in (Mode.DWELLING, Mode.REFUELING):
            self.vehicle.resume()
        self.mode = Mode.DRIVE

    def _start_dwell(self) -> bool:
        """Stop at the end of the current block for dwell_s (parked off the lane)."""
        self.stats["dwells"] += 1
        if self.mode in (Mode.DWELLING, Mode.REFUELING):
            self.mode = Mode.DWELLING
            self.stop_until = self.t + self.cfg.dwell_s
            return True
        try:
            self.vehicle.stop_at_block_end(
                self.road.ids[self.cur], float(self.road.length[self.cur])
            )
        except self.backend.exception:
            return False  # too close to the stop to brake: not possible here
        self.mode = Mode.DWELL_TRIP
        return True

    def _need_fuel(self) -> bool:
        return self.fuel_l < self.cfg.refuel_threshold * self.tank_l

    def _go_refuel(self, road: str) -> None:
        self.speeds.sync(None)  # routing reads every edge's speed
        best = None
        for st in self.scenario.stations:
            r = self.vehicle.find_route(road, st.edge)
            if r.edges and (best is None or r.travelTime < best[0]):
                best = (r.travelTime, st, list(r.edges))
        if best is None:
            return  # no station reachable from here: keep patrolling, try at the next junction
        _, st, edges = best
        self.vehicle.route_to(edges)
        self.vehicle.park_at(st.id)
        self.mode = Mode.REFUEL_TRIP

    def _reroute_from_dead_end(self, road: str) -> bool:
        self.speeds.sync(None)  # routing reads every edge's speed
        for target in self.scenario.patrol.start_edges:
            r = self.vehicle.find_route(road, target)
            if r.edges:
                self.vehicle.route_to(list(r.edges))
                return True
        return False
