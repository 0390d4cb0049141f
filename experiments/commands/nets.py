"""`patrol nets build | list`: build a scenario from its recipe (any OSM extract: `nets build-osm`)."""

from __future__ import annotations

import argparse
import time

from experiments.paths import data_dir
from sumo_nets.recipes import available_recipes, build_scenario


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("build", help="build a scenario recipe into build/scenarios/<name>/")
    p.add_argument("--scenario", required=True, help=f"recipe ({', '.join(available_recipes())})")
    p.add_argument("--build-dir", default=None, help="default: build/")
    p.add_argument("--data-dir", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_build)
    ls = verbs.add_parser("list", help="list scenario recipes")
    ls.set_defaults(func=lambda a: print("\n".join(available_recipes())) or 0)


def _build(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    path = build_scenario(
        args.scenario, build=args.build_dir, data=data_dir(args.data_dir), seed=args.seed
    )
    print(f"built {path.parent} in {time.perf_counter() - t0:.1f} s")
    return 0
