"""`patrol experiments run|list`: the study's experiments, as configs (docs/experiments.md).

- ``run NAME [--budget quick|medium|paper] [--jobs N] [--ray [ADDRESS]]``: every unit of the
  config that is not finished, then ``RUNS_DIR/experiments/NAME/``; a killed run,
  re-run, finishes the rest; ``--partial``: nothing run, the folder from the finished units.
- ``list``: what each config runs, and how much of it is done.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path


def register(verbs: argparse._SubParsersAction) -> None:
    r = verbs.add_parser("run", help="run (or finish) one experiment of the study")
    r.add_argument("name", help="a config of experiments/configs (or a YAML path)")
    r.add_argument(
        "--budget", default="quick", help="a named budget of the config: quick | medium | paper"
    )
    r.add_argument("--jobs", type=int, default=1, help="units at a time on this machine")
    r.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the units as Ray tasks (a local instance without ADDRESS)")  # fmt: skip
    r.add_argument("--runs-dir", default="runs")
    r.add_argument("--build-dir", default=None)
    r.add_argument("--partial", action="store_true",
                   help="run nothing: write the tables, figures and summary from the units "
                        "finished so far (a run of several sessions, halfway)")  # fmt: skip
    r.set_defaults(func=_run)

    ls = verbs.add_parser("list", help="what each experiment runs and what is done")
    ls.add_argument("--budget", default="quick")
    ls.add_argument("--runs-dir", default="runs")
    ls.add_argument("--build-dir", default=None)
    ls.set_defaults(func=_list)


def _run(args: argparse.Namespace) -> int:
    from experiments.study import run_experiment

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    lines, folder = run_experiment(args.name, args.budget, runs_dir=Path(args.runs_dir),
                                   build_dir=args.build_dir, jobs=args.jobs, ray=args.ray,
                                   say=_say, partial=args.partial)  # fmt: skip
    for line in lines:
        print(line, flush=True)
    return 0 if folder else 1


def _list(args: argparse.Namespace) -> int:
    from experiments import study_config
    from experiments.study import status

    for name in study_config.config_names():
        cfg = study_config.load(name)
        print(f"{name}: {cfg.title}")
        print(f"  {cfg.analysis}; learners {', '.join(cfg.algos) or '—'}; "
              f"heuristics {', '.join(cfg.heuristics)}")  # fmt: skip
        for b in cfg.budgets.values():
            cities = ", ".join(f"{c.scenario} (train {c.train_traffic}, eval {c.eval_traffic})"
                               for c in b.cities)  # fmt: skip
            print(f"  {b.name}: seeds {b.seeds}, training shifts {b.shifts} a run, held-out "
                  f"shifts {b.episodes}; {cities}")  # fmt: skip
        if args.budget in cfg.budgets:
            done, total, word = status(cfg, args.budget, runs_dir=Path(args.runs_dir),
                                       build_dir=args.build_dir)  # fmt: skip
            print(f"  {args.budget}: {done}/{total} units done; {word}")
    return 0


def _say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)
