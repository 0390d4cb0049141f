"""Edge speeds in SUMO during an episode: SUMO's own (micro, none) or the recording's (replay).

In ``replay`` the patrol drives alone and each edge's speed limit follows the
recording interval of the moment. Lazily: SUMO gets an interval's speed only
on the edges the patrol can feel — its route (set again at each decision) and
the exits it observes — not on every edge of the city at every boundary.
Routing (to a station, out of a dead end) and whole-network queries first
bring every edge up to date (``sync(None)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from patrol_io.shifts import shift_window_s
from patrol_sim.traffic import SpeedReplay


class EdgeSpeeds:
    """micro and none: SUMO's own speeds; nothing to set (the null case of replay)."""

    next_s = np.inf  # SUMO time of the next recording interval

    def begin(self, conn: Any, shift: str, t0: float, t_end: float) -> float:
        """A new episode on ``conn`` starting at ``t0``; returns the episode's end."""
        return t_end

    def interval(self, t: float) -> None:
        """Enter the recording interval of time ``t``."""

    def follow(self, edges: Sequence[int] | None) -> None:
        """The patrol's route is now ``edges`` (None: a long route, every edge counts)."""

    def sync(self, edges: Sequence[int] | None) -> None:
        """Give these edges (None: all) the current interval's speed in SUMO."""


class ReplaySpeeds(EdgeSpeeds):
    """replay: the recording's speeds of the current interval on the edges the patrol feels."""

    def __init__(self, replay: SpeedReplay, ids: list[str], free_speed: np.ndarray) -> None:
        self._replay = replay
        self._ids = ids
        self._free_speed = free_speed

    def begin(self, conn: Any, shift: str, t0: float, t_end: float) -> float:
        replay = self._replay
        self._set_speed = conn.edge.setMaxSpeed
        self._speeds = replay.shift_speeds(shift)
        first, end = shift_window_s(shift)
        if replay.recorded_s(shift) < end - first:  # a partial recording ends the shift
            t_end = min(t_end, t0 + replay.recorded_s(shift))
        self._t0 = t0
        self._now = self._free_speed.copy()  # what load left on the edges
        self._route: Sequence[int] | None = ()
        self.next_s = t0  # interval 0 from the first step
        self.interval(t0)
        return t_end

    def interval(self, t: float) -> None:
        # by time since the shift's start; a longer (DST) shift keeps the last interval
        period = self._replay.period_s
        k = min(int((t - self._t0) // period), len(self._speeds) - 1)
        self._target = self._speeds[k]
        self.next_s = self._t0 + (k + 1) * period
        self.sync(self._route)

    def follow(self, edges: Sequence[int] | None) -> None:
        self._route = edges
        self.sync(edges)

    def sync(self, edges: Sequence[int] | None) -> None:
        target, now = self._target, self._now
        todo = np.flatnonzero(target != now).tolist() if edges is None else edges
        set_speed, ids = self._set_speed, self._ids
        for j in todo:
            if now[j] != target[j]:
                set_speed(ids[j], float(target[j]))
                now[j] = target[j]
