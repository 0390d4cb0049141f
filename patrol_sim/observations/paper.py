"""``paper``: the study's state — one-hot coming junction, zone risk vector ρ_t, telemetry η_t.

Tied to one city (its junctions and zones): a policy on it does not transfer.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from patrol_io.scenario_file import scenario_file
from patrol_sim.observations.base import Observation
from patrol_sim.risk import HourlyRisk, RiskTableError
from patrol_sim.telemetry import N_TELEMETRY


class PaperObservation(Observation):
    name = "paper"

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        sc = env.scenario
        tables = env.risk_tables  # the scenario's, or EnvConfig.risk_dir's
        if "zone_risk" not in tables:
            raise RiskTableError(f"{scenario_file(sc.root)}: obs_mode 'paper' needs risk.zone_risk")
        self.zone_risk = HourlyRisk.from_parquet(tables["zone_risk"], "zone_id")
        znz = self.zone_risk.risk[self.zone_risk.risk > 0]
        self.zone_scale = float(np.quantile(znz, 0.99)) if znz.size else 1.0
        self.dim = len(env.road.node_ids) + len(self.zone_risk.keys) + N_TELEMETRY

    def reset(self, epoch0: int, n_hours: int, what: str) -> None:
        self.zone_hours = self.zone_risk.risk[self.zone_risk.hour_rows(epoch0, n_hours, what=what)]

    def __call__(
        self, gamma: float, rng: np.random.Generator, tel: np.ndarray, hour_of_day: float
    ) -> np.ndarray:
        env = self.env
        road, cur = env.road, env.cur
        node = int(road.to_node[cur])
        if rng.random() > gamma:  # GNSS error: the agent believes it is at a neighbouring junction
            nbrs = road.succ[cur]
            if nbrs:
                node = int(road.to_node[nbrs[int(rng.integers(len(nbrs)))]])
        onehot = np.zeros(len(road.node_ids), dtype=np.float32)
        onehot[node] = 1.0
        zr = self.zone_hours[env.hour_index()] / self.zone_scale
        noise_sd = env.cfg.telemetry.gnss_risk_noise * (1.0 - gamma)
        if noise_sd > 0:
            zr = np.maximum(zr + rng.normal(0, noise_sd, zr.shape), 0)
        return np.concatenate([onehot, zr.astype(np.float32), tel])
