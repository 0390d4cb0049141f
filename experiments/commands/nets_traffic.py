"""`patrol nets traffic`: record a scenario's background traffic for the env's replay mode."""

from __future__ import annotations

import argparse
import json
import time

from experiments.paths import resolve_scenario
from patrol_io.shifts import SHIFTS


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "traffic",
        help="record edge speeds of the background traffic per shift (traffic='replay')",
        description="One SUMO run per shift writes edgeData into <scenario>/traffic/ with the "
        "inputs' hashes; the env's traffic='replay' refuses a missing or stale recording.",
    )
    p.add_argument("--scenario", required=True, help="built scenario name or folder")
    p.add_argument("--shift", nargs="+", default=list(SHIFTS), choices=list(SHIFTS))
    p.add_argument("--period", type=int, default=300, help="recording interval, s")
    p.add_argument("--seed", type=int, default=0, help="SUMO seed of the recording run")
    p.add_argument(
        "--hours", type=float, default=None,
        help="record only the first hours of each shift (replay episodes end there)",
    )  # fmt: skip
    p.add_argument("--build-dir", default=None)
    p.set_defaults(func=_record)


def _record(args: argparse.Namespace) -> int:
    from patrol_sim.traffic import record_traffic

    t0 = time.perf_counter()
    sdir = resolve_scenario(args.scenario, args.build_dir)
    meta = record_traffic(
        sdir, shifts=args.shift, period_s=args.period, seed=args.seed, hours=args.hours
    )
    shifts = json.loads(meta.read_text())["shifts"]
    print(f"wrote {meta.parent} (shifts {', '.join(shifts)}) in {time.perf_counter() - t0:.1f} s")
    return 0
