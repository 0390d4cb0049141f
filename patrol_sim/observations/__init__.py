"""Observation functions: what an agent sees at a decision, one module each.

As sumo-rl's pluggable observation functions: ``EnvConfig.obs_mode`` names one
of :data:`OBSERVATIONS`; the env makes it once (``make_observation(name,
env)``), calls its ``reset`` at each episode's start and itself at each
decision. A new observation is one new module and one line here.
"""

from __future__ import annotations

from typing import Any

from patrol_sim.observations.base import OBS_HIGH, Observation
from patrol_sim.observations.local import LocalObservation
from patrol_sim.observations.paper import PaperObservation
from patrol_sim.observations.reach import ReachObservation

OBSERVATIONS: dict[str, type[Observation]] = {
    "local": LocalObservation,
    "reach": ReachObservation,
    "paper": PaperObservation,
}

__all__ = ["OBSERVATIONS", "OBS_HIGH", "Observation", "make_observation"]


def make_observation(name: str, env: Any) -> Observation:
    if name not in OBSERVATIONS:
        raise ValueError(f"obs_mode must be one of {list(OBSERVATIONS)}, not {name!r}")
    return OBSERVATIONS[name](env)
