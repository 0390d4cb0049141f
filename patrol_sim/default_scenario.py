"""The embedded default scenario: what ``gym.make("PatrolTestbed/Patrol-v0")`` drives.

The synthetic city (a georeferenced ``netgenerate`` grid with planted risk,
no data needed): ``build/scenarios/synthetic`` under the working directory if
it is built there, else built there on first use (a few seconds).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

DEFAULT_NAME = "synthetic"


def default_scenario(build: str | Path = "build") -> Path:
    """The built synthetic city, built on first use."""
    folder = Path(build) / "scenarios" / DEFAULT_NAME
    if not (folder / "scenario.yaml").is_file():
        import yaml

        import sumo_nets
        from sumo_nets import synthetic

        recipe_dir = Path(sumo_nets.__file__).parent / DEFAULT_NAME
        recipe = yaml.safe_load((recipe_dir / "recipe.yaml").read_text())
        recipe.update(name=DEFAULT_NAME, _recipe_dir=str(recipe_dir))
        synthetic.build(recipe, out_dir=folder, data_dir=None, seed=0)
    return folder


def make_env(scenario: str | Path | None = None, **kwargs: Any) -> Any:
    """Gymnasium entry point: ``PatrolEnv`` on ``scenario``, the synthetic city by default."""
    from patrol_sim.env import PatrolEnv

    return PatrolEnv(scenario if scenario is not None else default_scenario(), **kwargs)
