"""The interface every observation function has."""

from __future__ import annotations

from typing import Any

import numpy as np

# features are normalised (risk by its 99th percentile), so most lie in [-1, 1];
# rare risk peaks can exceed 1 and are clipped at OBS_HIGH
OBS_HIGH = 100.0


class Observation:
    """The vector an agent sees at each decision, read from the env's state and queries."""

    name: str
    dim: int  # the vector's length

    def __init__(self, env: Any) -> None:
        self.env = env

    def reset(self, epoch0: int, n_hours: int, what: str) -> None:
        """A new episode's shift (its first hour, Unix s; its length in hours; its name)."""

    def __call__(
        self, gamma: float, rng: np.random.Generator, tel: np.ndarray, hour_of_day: float
    ) -> np.ndarray:
        """The observation now; ``gamma`` the GNSS confidence, ``tel`` the telemetry read."""
        raise NotImplementedError
