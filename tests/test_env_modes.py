"""The env's per-mode step handlers: a dwell parks the patrol for dwell_s, no longer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from patrol_sim.env import PatrolEnv


@pytest.mark.parametrize("dwell_s", [120.0, 300.0])
def test_a_dwell_parks_the_patrol_for_dwell_s(synthetic_build: Path, dwell_s: float) -> None:
    env = PatrolEnv(synthetic_build, traffic="none", dwell_s=dwell_s, record_every_s=1.0)
    try:
        env.reset(seed=4)
        _, _, _, _, info = env.step(2 * env.K)  # the dwell slot
        traj = env.trajectory()
        still = np.hypot(*(traj[:, 1:] - traj[-1, 1:]).T) < 0.01
        first = len(still) - int(np.argmin(still[::-1])) if not still.all() else 0
        parked = traj[-1, 0] - traj[first, 0]  # seconds the patrol stood where the dwell ended
        # from the step it stopped (dwell_s counts from there) to the step the dwell ended
        assert parked == dwell_s and traj[-1, 0] == info["sim_time"]
        assert info["elapsed_s"] > dwell_s  # and it drove to the block's end first
        exits, n_visits = env.exits(), len(env.visits)
        _, _, _, _, after = env.step(0)
        t_first, first = env.visits[n_visits]  # the dwell ends: at once onto exit 0
        assert first == exits[0] and t_first - info["sim_time"] < 10.0
    finally:
        env.close()
