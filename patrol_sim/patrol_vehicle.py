"""The patrol car in SUMO: its names, insertion, route, speed cap and stops.

What the environment asks SUMO to do with the patrol, in one place; the env
decides *when* (its modes), this module *how* (which TraCI calls).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from traci import constants as tc

from patrol_sim.network import RoadNetwork
from patrol_sim.replay_speeds import EdgeSpeeds
from patrol_sim.scenario import PatrolSpec

PATROL_ID = "patrol_0"

# what the env reads of the patrol each SUMO step (one subscription, no per-step calls)
PATROL_VARS = (
    tc.VAR_ROAD_ID,
    tc.VAR_POSITION,
    tc.VAR_SPEED,
    tc.VAR_FUELCONSUMPTION,
    tc.VAR_DISTANCE,
    tc.VAR_STOPSTATE,
)
SIM_VARS = (tc.VAR_TELEPORT_STARTING_VEHICLES_IDS, tc.VAR_ARRIVED_VEHICLES_IDS)

# Bits of vehicle.getStopState (SUMO's TraCI docs; traci.constants has the setStop
# flags, which differ: STOP_PARKING_AREA is 0x40 there, the state bit 0x80 here)
STOPSTATE_STOPPED = 0x01
STOPSTATE_PARKING_AREA = 0x80


class PatrolVehicle:
    """The patrol's SUMO vehicle and its *plan*: the edges of its SUMO route, and where it is.

    ``attach`` binds it to an episode's SUMO connection. The plan starts on the
    current edge; :meth:`crossed` moves along it as the patrol is seen on later edges.
    """

    def __init__(
        self, road: RoadNetwork, patrol: PatrolSpec, speeds: EdgeSpeeds, *, step_reach_m: float
    ) -> None:
        self.road = road
        self.vtype = patrol.vtype
        self.vmax = patrol.max_speed  # its vType's maxSpeed: the cap when not scanning
        self._speeds = speeds
        # the farthest the patrol drives in one SUMO step
        self._step_reach_m = step_reach_m
        self._continuations: dict[int, list[int]] = {}
        self._pair_routes: dict[tuple[int, int], str] = {}  # SUMO route ids, this episode
        self.conn: Any = None
        self.plan: list[int] = []  # the edges of the patrol's SUMO route ...
        self.plan_at = 0  # ... and where the current edge is on it
        self.teleported = False  # SUMO teleported it since it was last seen on its plan

    def attach(self, conn: Any) -> None:
        """A new episode's SUMO: ``load`` dropped the routes the last episode added."""
        self.conn = conn
        self._pair_routes.clear()

    # ------------------------------------------------------------------ the plan
    def set_plan(self, edges: list[int]) -> None:
        """The patrol's new SUMO route; it starts on the current edge."""
        self.plan = edges
        self.plan_at = 0
        self.teleported = False

    def crossed(self, j: int) -> list[int]:
        """The patrol is seen on edge ``j``: the edges of its route it crossed unseen.

        An edge shorter than one step's drive can be entered and left within one
        SUMO step; the patrol drove it. Edges a teleport jumped over were not
        driven and are not returned; off the known route (cannot happen without
        a teleport) the plan starts again at ``j``.
        """
        plan, at = self.plan, self.plan_at
        try:
            k = plan.index(j, at + 1)
        except ValueError:
            self.set_plan([j])
            return []
        skipped = [] if self.teleported else plan[at + 1 : k]
        self.teleported = False
        self.plan_at = k
        return skipped

    def route_next(self, cur: int, nxt: int) -> None:
        """Route the patrol over its edge and then ``nxt`` (and a provisional continuation).

        SUMO removes a vehicle that reaches the end of its route, so a route must
        reach farther than the patrol drives in one step: when ``nxt`` is shorter,
        the route goes on straight ahead (:meth:`_continuation`) and the decision
        at the next edge the patrol is seen on replaces the rest.

        By route id: SUMO adds each (edge, exit) route once per episode, and
        ``setRouteID`` costs a sixth of ``setRoute`` with a new edge list (which
        builds a new route each call; measured in docs/benchmarks.md).
        """
        plan = [cur, nxt, *self._continuation(nxt)]
        self.set_plan(plan)
        self._speeds.follow(tuple(plan))
        rid = self._pair_routes.get((cur, nxt))
        if rid is None:
            rid = self._pair_routes[(cur, nxt)] = f"patrol_next_{cur}_{nxt}"
            self.conn.route.add(rid, [self.road.ids[j] for j in plan])
        self.conn.vehicle.setRouteID(PATROL_ID, rid)

    def _continuation(self, nxt: int) -> list[int]:
        """Edges straight ahead of ``nxt`` until the route beyond the current edge is
        longer than one step's drive (none for an edge that long by itself)."""
        cont = self._continuations.get(nxt)
        if cont is None:
            cont = []
            reach, j = float(self.road.length[nxt]), nxt
            while reach <= self._step_reach_m and self.road.succ[j]:
                angles = self.road.succ_angle[j]
                j = self.road.succ[j][int(np.argmin(np.abs(angles)))]
                cont.append(j)
                reach += float(self.road.length[j])
            self._continuations[nxt] = cont
        return cont

    def route_to(self, edges: list[str]) -> None:
        """A long route (to a station, out of a dead end): every edge follows the recording."""
        self.conn.vehicle.setRoute(PATROL_ID, edges)
        self.set_plan([self.road.index[e] for e in edges])
        self._speeds.follow(None)

    def find_route(self, from_edge: str, to_edge: str) -> Any:
        """SUMO's quickest route for the patrol's vType (``.edges`` empty: none)."""
        return self.conn.simulation.findRoute(from_edge, to_edge, vType=self.vtype)

    # --------------------------------------------------------- in and out of SUMO
    def add(self, edge_id: str, attempt: int) -> None:
        """Put the patrol on ``edge_id`` (SUMO inserts it within the next steps)."""
        c = self.conn
        rid = f"patrol_route_{attempt}_{edge_id}"  # one per edge tried
        c.route.add(rid, [edge_id])
        c.vehicle.add(
            PATROL_ID, rid, typeID=self.vtype, depart="now", departLane="best",
            departPos="base", departSpeed="0",
        )  # fmt: skip
        c.vehicle.subscribe(PATROL_ID, PATROL_VARS)
        c.simulation.subscribe(SIM_VARS)
        j = self.road.index[edge_id]
        self.set_plan([j])
        self._speeds.follow((j,))

    def present(self) -> bool:
        return PATROL_ID in self.conn.vehicle.getIDList()

    def remove(self) -> None:
        self.conn.vehicle.remove(PATROL_ID)

    # ------------------------------------------------------------ speed and stops
    def set_max_speed(self, speed: float) -> None:
        self.conn.vehicle.setMaxSpeed(PATROL_ID, speed)

    def stop_at_block_end(self, edge: str, length: float) -> None:
        """Park off the lane at the end of ``edge`` until resumed (raises when too close)."""
        self.conn.vehicle.setStop(
            PATROL_ID, edge, pos=max(length - 1.0, 0.1), laneIndex=0, duration=1e7,
            flags=tc.STOP_PARKING,
        )  # fmt: skip

    def park_at(self, parking_area: str) -> None:
        self.conn.vehicle.setParkingAreaStop(PATROL_ID, parking_area, duration=1e7)

    def resume(self) -> None:
        self.conn.vehicle.resume(PATROL_ID)


def reinsert_candidates(
    road: RoadNetwork, cur: int, n: int = 4, min_length_m: float = 20.0
) -> list[str]:
    """The current edge and the next ones ahead, long enough to insert a car on.

    (An edge shorter than a car is left in the first step: the patrol would
    arrive at once and be lost again.)
    """
    out: list[str] = []
    seen = {cur}
    queue = deque([cur])
    while queue and len(out) < n:
        j = queue.popleft()
        if road.length[j] >= min_length_m:
            out.append(road.ids[j])
        for k in road.succ[j]:
            if k not in seen:
                seen.add(k)
                queue.append(k)
    return out or [road.ids[cur]]
