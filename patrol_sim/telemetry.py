"""Telemetry η_t: GNSS confidence, visual entropy, fuel, speed, scan flag.

Each channel has its own noise level (scenario/experiment settings), so the
same agent can be evaluated under rising sensor noise. GNSS confidence drops
inside configurable degradation zones (urban canyons, tunnels).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class GnssZone:
    """A circle (net coordinates via lon/lat at env start) where GNSS confidence falls."""

    lat: float
    lon: float
    radius_m: float
    confidence: float = 0.3


@dataclass
class TelemetryConfig:
    gnss_base: float = 0.97
    gnss_noise: float = 0.02
    gnss_zones: list[GnssZone] = field(default_factory=list)
    visual_noise: float = 0.05
    fuel_noise: float = 0.0
    speed_noise: float = 0.3  # m/s
    # GNSS loss degrades what the agent sees: noise on risk features scales with (1 - gamma)
    gnss_risk_noise: float = 0.5
    speed_scale: float = 20.0  # m/s, normalisation

    def scaled(self, factor: float) -> TelemetryConfig:
        """The same settings with every noise level multiplied (robustness sweeps)."""
        return TelemetryConfig(
            gnss_base=self.gnss_base,
            gnss_noise=self.gnss_noise * factor,
            gnss_zones=self.gnss_zones,
            visual_noise=self.visual_noise * factor,
            fuel_noise=self.fuel_noise * factor,
            speed_noise=self.speed_noise * factor,
            gnss_risk_noise=self.gnss_risk_noise * factor,
            speed_scale=self.speed_scale,
        )


def darkness(hour_of_day: float) -> float:
    """0 in daylight, 1 at night, smooth dawn (5-8 h) and dusk (17-20 h)."""
    h = hour_of_day % 24
    if 8 <= h < 17:
        return 0.0
    if 5 <= h < 8:
        return 1.0 - (h - 5) / 3
    if 17 <= h < 20:
        return (h - 17) / 3
    return 1.0


N_TELEMETRY = 5


class Telemetry:
    def __init__(self, cfg: TelemetryConfig, edge_zone_conf: np.ndarray) -> None:
        self.cfg = cfg
        self.edge_conf = edge_zone_conf  # [E] GNSS ceiling per edge (1 outside zones)

    def read(
        self,
        rng: np.random.Generator,
        *,
        edge: int,
        hour_of_day: float,
        fuel_frac: float,
        speed: float,
        scan: bool,
    ) -> np.ndarray:
        c = self.cfg
        # one draw for the four noisy channels (GNSS, visual, fuel, speed)
        z = rng.standard_normal(4).tolist()
        gamma = min(c.gnss_base, float(self.edge_conf[edge])) - abs(z[0] * c.gnss_noise)
        phi = 0.2 + 0.6 * darkness(hour_of_day) + z[1] * c.visual_noise
        fuel = fuel_frac + z[2] * c.fuel_noise
        spd = (speed + z[3] * c.speed_noise) / c.speed_scale
        return np.array(
            [_unit(gamma), _unit(phi), _unit(fuel), max(spd, 0.0), float(scan)], dtype=np.float32
        )


def _unit(v: float) -> float:
    return 0.0 if v < 0.0 else 1.0 if v > 1.0 else float(v)
