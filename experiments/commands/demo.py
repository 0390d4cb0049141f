"""`patrol demo run`: what `make run` does on a fresh machine (the work: :mod:`experiments.demo`)."""

from __future__ import annotations

import argparse
import json

from patrol_io.shifts import SHIFTS


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("run", help="the end-to-end demo on the synthetic city")
    p.add_argument("--scenario", default="synthetic")
    p.add_argument("--runs-dir", default="runs")
    p.add_argument("--build-dir", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shift", default=None, choices=list(SHIFTS), help="default: EnvConfig's")
    p.add_argument("--shifts", type=int, default=None,
                   help="shifts every policy is evaluated on, the page shows their mean ± CI "
                   "(default: experiments.demo.EVAL_SHIFTS, 3)")  # fmt: skip
    p.add_argument("--rebuild", action="store_true", help="rebuild the scenario even if present")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from experiments.demo import EVAL_SHIFTS, run_demo
    from patrol_sim.env import EnvConfig

    summary = run_demo(
        scenario=args.scenario,
        runs_dir=args.runs_dir,
        build_dir=args.build_dir,
        seed=args.seed,
        shift=args.shift or EnvConfig.shift,
        shifts=args.shifts or EVAL_SHIFTS,
        rebuild=args.rebuild,
    )
    print(json.dumps(summary, indent=1, default=float))
    return 0
