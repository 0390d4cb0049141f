"""``reach``: ``local`` plus, per exit slot, the best unwatched risk per second beyond it
(:class:`patrol_sim.reach.ReachFeatures`: the risk tour's quantity, per exit)."""

from __future__ import annotations

from typing import Any

import numpy as np

from patrol_sim.observations.local import LocalObservation
from patrol_sim.reach import ReachFeatures


class ReachObservation(LocalObservation):
    name = "reach"

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.dim += env.K
        self._reach = ReachFeatures(
            env.road, risk_scale=env.risk_scale, idle_cap_s=env.cfg.reward.idle_cap_s
        )

    def __call__(
        self, gamma: float, rng: np.random.Generator, tel: np.ndarray, hour_of_day: float
    ) -> np.ndarray:
        return np.concatenate([super().__call__(gamma, rng, tel, hour_of_day), self.reach()])

    def reach(self) -> np.ndarray:
        """Per exit slot (zero-padded to K): the best unwatched risk per second beyond it."""
        env = self.env
        exits = env.exits()
        out = np.zeros(env.K, dtype=np.float32)
        out[: len(exits)] = self._reach(
            exits, env.travel_times_now(), env.edge_risk_now(), env.idleness_now()
        )
        return out
