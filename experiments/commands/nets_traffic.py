"""`patrol nets traffic | profile`: record a scenario's background traffic for the env's replay
mode; profile plain SUMO's speed and traffic per option (docs/networks.md, "Profile")."""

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
    pr = verbs.add_parser(
        "profile",
        help="plain SUMO per option: CPU per simulated hour and the traffic state (no patrol)",
        description="Warm the network up once per peak (saved SUMO state), then run each "
        "variant from it for a window, with base runs between them (--ref-every); writes "
        "profile.json and profile.md into --out, each run to runs/rows.jsonl as it ends.",
    )
    pr.add_argument("--scenario", required=True, help="built scenario name or folder")
    pr.add_argument("--variants", nargs="+", default=None,
                    help="variant names (sumo_nets.sumo_profile.VARIANTS; default all)")  # fmt: skip
    pr.add_argument("--peaks", nargs="+", type=float, default=[7.0, 16.0],
                    help="warm-up starts, hours since midnight (the window follows the warm-up)")  # fmt: skip
    pr.add_argument("--warmup", type=float, default=1800.0, help="warm-up from empty, s")
    pr.add_argument("--window", type=float, default=600.0, help="measured window, s")
    pr.add_argument("--workers", type=int, default=1, help="SUMO runs at once")
    pr.add_argument("--ref-every", type=int, default=1, help="variants between base runs")
    pr.add_argument("--timeout", type=float, default=None,
                    help="wall seconds after which a run is stopped (a row with its error)")  # fmt: skip
    pr.add_argument("--out", default=None, help="default: runs/nets/<name>/profile")
    pr.add_argument("--build-dir", default=None)
    pr.set_defaults(func=_profile)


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


def _profile(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sumo_nets import sumo_profile as sp

    sdir = resolve_scenario(args.scenario, args.build_dir)
    names = args.variants or [v.name for v in sp.VARIANTS]
    unknown = [n for n in names if n not in sp.VARIANT_BY_NAME]
    if unknown:
        print(f"unknown variants {unknown}; known: {', '.join(sp.VARIANT_BY_NAME)}")
        return 2
    out = Path(args.out or Path("runs") / "nets" / sdir.name / "profile")
    out.mkdir(parents=True, exist_ok=True)
    sumocfg = next(sdir.glob("*.sumocfg"))
    windows = []
    for h in args.peaks:
        begin = h * 3600 + args.warmup
        state = out / f"state_{int(begin)}.xml.gz"
        if not state.exists():  # one warm-up per peak, kept for the next profile
            sp.save_window_state(sumocfg, begin=h * 3600, warmup_s=args.warmup, out=state)
        windows.append((begin, state))
    rows = sp.profile(sdir.resolve(), [sp.VARIANT_BY_NAME[n] for n in names],
                      windows=windows, window_s=args.window, work=out / "runs",
                      workers=args.workers, ref_every=args.ref_every, warmup_s=args.warmup,
                      timeout_s=args.timeout)  # fmt: skip
    (out / "profile.json").write_text(json.dumps(rows, indent=1) + "\n")
    (out / "profile.md").write_text(sp.markdown_table(rows))
    print(sp.markdown_table(rows))
    return 0
