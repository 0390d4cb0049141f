"""The embedded default scenario: what ``gym.make("PatrolTestbed/Patrol-v0")`` drives.

The synthetic city (a georeferenced grid with planted risk, no data needed):
``build/scenarios/synthetic`` under the working directory if it is built
there, else built there on first use (a few seconds) by ``patrol nets build``,
run as a command so the simulator does not depend on the network builders.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

from patrol_io.scenario_file import is_built

DEFAULT_NAME = "synthetic"


def default_scenario(build: str | Path = "build") -> Path:
    """The built synthetic city under ``build``, built on first use."""
    folder = Path(build) / "scenarios" / DEFAULT_NAME
    if not is_built(folder):
        cmd = [sys.executable, "-m", "experiments.cli", "nets", "build", "--scenario",
               DEFAULT_NAME, "--build-dir", str(build)]  # fmt: skip
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            msg = (
                f"building the default scenario into {folder} failed ({' '.join(cmd[1:])}): "
                f"{res.stderr.strip()[-500:]}"
            )
            raise RuntimeError(msg)
    return folder


def make_env(scenario: str | Path | None = None, **kwargs: Any) -> Any:
    """Gymnasium entry point: ``PatrolEnv`` on ``scenario``, the synthetic city by default."""
    from patrol_sim.env import PatrolEnv

    return PatrolEnv(scenario if scenario is not None else default_scenario(), **kwargs)
