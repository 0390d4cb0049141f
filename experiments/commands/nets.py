"""`patrol nets build`: build a scenario from its recipe, or from an OSM file."""

from __future__ import annotations

import argparse
import importlib
import time
from pathlib import Path
from typing import Any

import yaml

from experiments.paths import data_dir, scenario_dir

RECIPES_DIR = Path(__file__).resolve().parents[2] / "sumo_nets"
KIND_MODULES = {
    "synthetic": "sumo_nets.synthetic",
    "osm": "sumo_nets.osm",
    "dc_gis": "sumo_nets.dc_gis",
}


class RecipeError(ValueError):
    """A scenario recipe is missing or malformed."""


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


def build_scenario(
    name: str, *, build: str | Path | None = None, data: str | Path | None = None, seed: int = 0
) -> Path:
    """Build recipe ``name`` into build/scenarios/<name>/ and return its scenario.yaml."""
    recipe = load_recipe(name)
    module = importlib.import_module(KIND_MODULES[recipe["kind"]])
    out = scenario_dir(name, build)
    return module.build(recipe, out_dir=out, data_dir=data_dir(data), seed=seed)


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("build", help="build a scenario into build/scenarios/<name>/")
    p.add_argument("--scenario", help=f"recipe name ({', '.join(available_recipes())})")
    p.add_argument("--osm", help="build from an OSM file (.osm, .osm.gz, .osm.pbf) instead")
    p.add_argument("--name", help="scenario name for --osm builds")
    p.add_argument("--bbox", help="W,S,E,N in degrees, for --osm builds")
    p.add_argument("--build-dir", default=None, help="default: build/")
    p.add_argument("--data-dir", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_build)
    ls = verbs.add_parser("list", help="list scenario recipes")
    ls.set_defaults(func=lambda a: print("\n".join(available_recipes())) or 0)


def _build(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    if args.osm:
        if not args.name:
            raise RecipeError("--osm needs --name for the scenario folder")
        osm = importlib.import_module("sumo_nets.osm")
        bbox = tuple(float(v) for v in args.bbox.split(",")) if args.bbox else None
        path = osm.build_from_file(
            Path(args.osm),
            name=args.name,
            bbox=bbox,
            out_dir=scenario_dir(args.name, args.build_dir),
            data_dir=data_dir(args.data_dir),
            seed=args.seed,
        )
    else:
        if not args.scenario:
            raise RecipeError("give --scenario NAME or --osm FILE --name NAME")
        path = build_scenario(
            args.scenario, build=args.build_dir, data=args.data_dir, seed=args.seed
        )
    print(f"built {path.parent} in {time.perf_counter() - t0:.1f} s")
    return 0
