"""``local``: per direction slot what lies just ahead, plus telemetry and the time of day.

City-agnostic: every feature is a ratio (risk by its 99th percentile, idleness
by its cap, travel time by two minutes), so a policy runs on any network.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from patrol_sim.observations.base import Observation
from patrol_sim.telemetry import N_TELEMETRY


class LocalObservation(Observation):
    name = "local"

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.dim = (env.K + 1) * 4 + N_TELEMETRY + 3

    def __call__(
        self, gamma: float, rng: np.random.Generator, tel: np.ndarray, hour_of_day: float
    ) -> np.ndarray:
        env = self.env
        vec = self.slot_features(gamma, rng)
        tod = 2 * np.pi * hour_of_day / 24.0
        progress = (env.t - env.t0) / max(env.t_end - env.t0, 1.0)
        return np.concatenate([vec, tel, [np.sin(tod), np.cos(tod), progress]])

    def slot_features(self, gamma: float, rng: np.random.Generator) -> np.ndarray:
        """Per slot: valid, risk ahead, idleness, expected travel time (all ~[0, 1])."""
        env = self.env
        cfg, K = env.cfg, env.K
        risk_h = env.edge_risk_now()  # float32: the features' arithmetic stays float32
        scale = env.risk_scale
        cap = cfg.reward.idle_cap_s
        noise_sd = cfg.telemetry.gnss_risk_noise * (1.0 - gamma)
        travel_times = env.exit_travel_times()
        succ, last, t, cur = env.road.succ, env.idle.last, env.t, env.cur
        rows = [[0.0, 0.0, 0.0, 0.0] for _ in range(K + 1)]
        for s, j in enumerate(succ[cur]):
            beyond = succ[j]
            ahead = risk_h[j] + (0.5 * float(max([risk_h[k] for k in beyond])) if beyond else 0.0)
            tt = travel_times[s]
            rows[s] = [1.0, ahead / scale, min((t - last[j]) / cap, 1.0), min(tt / 120.0, 5.0)]
        rows[K] = [
            1.0,
            risk_h[cur] / scale,
            min(env.cur_entry_idle / cap, 1.0),
            cfg.dwell_s / 120.0,
        ]
        feats = np.array(rows, dtype=np.float32)
        if noise_sd > 0:
            feats[:, 1] = np.maximum(feats[:, 1] + rng.normal(0, noise_sd, K + 1) * feats[:, 0], 0)
        return feats.reshape(-1)
