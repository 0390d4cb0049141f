"""Scenario recipes: the folders under ``sumo_nets/`` and the builder each names (docs/networks.md).

A recipe is ``sumo_nets/<name>/recipe.yaml``; its ``kind`` picks the builder
module (synthetic grid, OSM extract, DC GIS lines), whose ``build`` writes the
scenario into ``<build>/scenarios/<name>/``.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import yaml

RECIPES_DIR = Path(__file__).resolve().parent
BUILD_DIR = Path("build")
KIND_MODULES = {
    "synthetic": "sumo_nets.synthetic",
    "osm": "sumo_nets.osm",
    "dc_gis": "sumo_nets.dc_gis",
}


class RecipeError(ValueError):
    """A scenario recipe is missing or malformed."""


# `nets build-osm --city NAME`: the shipped recipe whose city, time zone and date window
# (the one its crime data covers) an ad-hoc build of that city takes
CITY_PRESETS = {"dc": "dc-downtown", "seattle": "seattle-downtown"}


def available_recipes() -> list[str]:
    return sorted(p.parent.name for p in RECIPES_DIR.glob("*/recipe.yaml"))


def load_recipe(name: str) -> dict[str, Any]:
    path = RECIPES_DIR / name / "recipe.yaml"
    if not path.exists():
        msg = (
            f"no scenario recipe {name!r} ({path} missing); known: {', '.join(available_recipes())}"
        )
        raise RecipeError(msg)
    recipe = yaml.safe_load(path.read_text())
    if not isinstance(recipe, dict) or recipe.get("kind") not in KIND_MODULES:
        msg = f"{path}: 'kind' must be one of {sorted(KIND_MODULES)}"
        raise RecipeError(msg)
    recipe.setdefault("name", name)
    recipe["_recipe_dir"] = str(path.parent)
    return recipe


def scenario_folder(name: str, build: str | Path | None = None) -> Path:
    """Where scenario ``name`` is built: ``<build>/scenarios/<name>`` (default build/)."""
    return Path(build or BUILD_DIR) / "scenarios" / name


def build_scenario(
    name: str, *, build: str | Path | None = None, data: Path | None = None, seed: int = 0
) -> Path:
    """Build recipe ``name`` into ``<build>/scenarios/<name>/``; return its scenario.yaml.

    ``data`` is the real-data folder the city recipes read (the synthetic city needs none).
    """
    recipe = load_recipe(name)
    module = importlib.import_module(KIND_MODULES[recipe["kind"]])
    out = scenario_folder(name, build)
    return module.build(recipe, out_dir=out, data_dir=data, seed=seed)
