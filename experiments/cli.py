"""The `patrol <stage> <verb>` command line: one sub-command module per stage.

Each stage module in :mod:`experiments.commands` exposes ``register(subparsers)``;
this file only wires them together, so stages can be added without touching
each other.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Stage name -> module under experiments.commands. Imported lazily so that
# `patrol nets build` does not pay for importing torch.
STAGES: dict[str, str] = {
    "nets": "experiments.commands.nets",
    "sim": "experiments.commands.sim",
    "data": "experiments.commands.data",
    "forecast": "experiments.commands.forecast",
    "demo": "experiments.commands.demo",
    "bench": "experiments.commands.bench",
}


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="patrol",
        description="Crime-risk-aware autonomous patrol testbed (SUMO + forecasting + RL).",
    )
    sub = parser.add_subparsers(dest="stage", metavar="<stage>", required=True)
    wanted = None
    if argv:
        first = next((a for a in argv if not a.startswith("-")), None)
        if first in STAGES:
            wanted = first
    for name, module_name in STAGES.items():
        if wanted is not None and name != wanted:
            # Register a placeholder so `--help` of another stage stays cheap.
            sub.add_parser(name)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.parse_args([*argv, "--help"])
        return 2
    try:
        return int(func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        # Our errors are ValueError subclasses with messages that name the file
        # and what to do; show them without a traceback.
        print(f"patrol {args.stage}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
