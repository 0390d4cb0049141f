"""The `patrol <stage> <verb>` command line.

Each stage lists the modules under :mod:`experiments.commands` that add its
verbs: every module exposes ``register(verbs)``, where ``verbs`` is the
stage's sub-parser collection, and sets ``func`` on each verb it adds. Stages
and verbs can so be added without touching each other.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from patrol_io.sumo_home import SumoNotFoundError, SumoToolError

STAGES: dict[str, tuple[str, list[str]]] = {
    "nets": (
        "build and inspect SUMO scenarios",
        [
            "experiments.commands.nets",
            "experiments.commands.nets_real",
            "experiments.commands.nets_traffic",
        ],
    ),
    "sim": ("run the patrol environment with a policy", ["experiments.commands.sim"]),
    "data": (
        "crime data: download, ingest, zones, snapping, explore",
        ["experiments.commands.data", "experiments.commands.data_risk"],
    ),
    "forecast": ("crime-risk forecasting and risk export", ["experiments.commands.forecast"]),
    "agents": (
        "train and evaluate patrol agents (DQN, DDQN, PPO, A2C, heuristics)",
        ["experiments.commands.agents"],
    ),
    "experiments": (
        "the study's experiments as configs: run, list, report (docs/experiments.md)",
        ["experiments.commands.experiments", "experiments.commands.report"],
    ),
    "demo": ("the embedded end-to-end demo (make run)", ["experiments.commands.demo"]),
    "bench": ("benchmarks: runs/bench/<name>.json", ["experiments.commands.bench"]),
}


def _stage_requested(argv: Sequence[str]) -> str | None:
    first = next((a for a in argv if not a.startswith("-")), None)
    return first if first in STAGES else None


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="patrol",
        description="Crime-risk-aware autonomous patrol testbed (SUMO + forecasting + RL).",
    )
    stages = parser.add_subparsers(dest="stage", metavar="<stage>", required=True)
    wanted = _stage_requested(argv)
    for name, (help_text, modules) in STAGES.items():
        stage = stages.add_parser(name, help=help_text, description=help_text)
        if wanted is not None and name != wanted:
            continue  # only import what this call needs (torch is slow to import)
        verbs = stage.add_subparsers(dest="verb", metavar="<verb>", required=True)
        for module_name in modules:
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name != module_name:
                    raise
                continue
            module.register(verbs)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, SumoToolError, SumoNotFoundError) as exc:
        # Our errors subclass ValueError and name the file, the element and what
        # to do: show them without a traceback.
        print(f"patrol {args.stage} {args.verb}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
