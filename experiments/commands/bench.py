"""`patrol bench run`: every benchmark module, or those named with --only."""

from __future__ import annotations

import argparse
import importlib

# bench name -> module exposing run(*, runs_dir, data_dir) -> Path
BENCHES: dict[str, str] = {
    "env": "experiments.bench.env_bench",
    "ingest": "experiments.bench.ingest_bench",
    "nets": "experiments.bench.nets_bench",
    "forecast": "experiments.bench.forecast_bench",
    "cities": "experiments.bench.cities_bench",
    "train": "experiments.bench.train_bench",
}


def register(verbs: argparse._SubParsersAction) -> None:
    run = verbs.add_parser("run", help="run benchmarks")
    run.add_argument("--runs-dir", default="runs")
    run.add_argument("--only", nargs="*", choices=sorted(BENCHES), help="subset of benches")
    run.add_argument("--data-dir", default=None)
    run.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    for name in args.only or list(BENCHES):
        try:
            module = importlib.import_module(BENCHES[name])
        except ModuleNotFoundError as exc:
            if exc.name != BENCHES[name]:
                raise
            print(f"bench {name}: not available yet, skipped")
            continue
        out = module.run(runs_dir=args.runs_dir, data_dir=args.data_dir)
        print(f"bench {name}: wrote {out}")
    return 0
