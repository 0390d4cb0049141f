"""The reward of one macro step (docs/environment.md has the formula).

    r = w_cov · Σ_e ρ_e(t_e) · min(I_e, I_cap)/3600      risk covered on traversed edges
      + w_cov · ∫_dwell ρ_e(t) dt/3600                    risk watched while dwelling
      − w_rev · Σ_e max(0, 1 − I_e / I_rev)               revisiting a just-patrolled edge
      − w_fuel · litres − w_time · hours
      + w_int · Σ severity of incidents intercepted
      − w_dry · 1[tank ran dry]

ρ_e is expected severity-weighted incidents per hour on edge e, I_e its
idleness (seconds since last patrolled) when the patrol enters it, so the
coverage term is the expected risk that accumulated unwatched on the edge.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RewardWeights:
    coverage: float = 100.0
    idle_cap_s: float = 7200.0
    revisit: float = 0.05
    revisit_window_s: float = 900.0
    fuel_per_l: float = 0.2
    time_per_h: float = 0.5
    intercept: float = 5.0
    dry: float = 50.0


def coverage(w: RewardWeights, risk_per_h: float, idle_s: float) -> float:
    """Risk covered by entering an edge: the risk that accumulated unwatched on it."""
    return risk_per_h * min(idle_s, w.idle_cap_s) / 3600.0


@dataclass
class StepAccount:
    """What happened during one macro step, for the reward and the metrics."""

    covered: float = 0.0  # severity-weighted expected incidents (traversal + dwell)
    revisit: float = 0.0
    fuel_l: float = 0.0
    hours: float = 0.0
    intercepted: float = 0.0
    ran_dry: bool = False

    def reward(self, w: RewardWeights) -> float:
        return (
            w.coverage * self.covered
            - w.revisit * self.revisit
            - w.fuel_per_l * self.fuel_l
            - w.time_per_h * self.hours
            + w.intercept * self.intercepted
            - (w.dry if self.ran_dry else 0.0)
        )

    def traversal(self, w: RewardWeights, risk_per_h: float, idle_s: float) -> None:
        self.covered += coverage(w, risk_per_h, idle_s)
        if idle_s < w.revisit_window_s:
            self.revisit += 1.0 - idle_s / w.revisit_window_s
