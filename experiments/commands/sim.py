"""`patrol sim run`: baseline policies through seeded shifts (headless, or watched in sumo-gui)."""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments.paths import resolve_scenario
from experiments.runinfo import write_run_info
from patrol_io.shifts import SHIFTS


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("run", help="run policies for some shifts and write metrics and maps")
    p.add_argument("--scenario", default="synthetic", help="built scenario name or folder")
    p.add_argument("--policy", nargs="+", default=["greedy"],
                   help="heuristics (agents.baselines.POLICIES: random, greedy, idleness, ...)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shift", default=None, choices=list(SHIFTS), help="default: EnvConfig's")
    p.add_argument("--date", default=None, help="YYYY-MM-DD (default: drawn from the window)")
    p.add_argument("--obs-mode", default=None, help="local | reach | paper (default: EnvConfig's)")
    p.add_argument("--no-background", action="store_true", help="run without background traffic")
    p.add_argument("--traci", action="store_true", help="use TraCI instead of libsumo")
    p.add_argument("--gui", action="store_true", help="watch in sumo-gui (implies --traci)")
    p.add_argument("--runs-dir", default="runs")
    p.add_argument("--name", default=None, help="run folder name (default: sim-<scenario>)")
    p.add_argument("--build-dir", default=None)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from agents.baselines import make_policy
    from experiments.figures import plot_patrol_map
    from experiments.patrol_runs import run_policies, write_rows
    from patrol_sim.env import EnvConfig, PatrolEnv

    sdir = resolve_scenario(args.scenario, args.build_dir)
    cfg = EnvConfig(
        shift=args.shift or EnvConfig.shift,
        obs_mode=args.obs_mode or EnvConfig.obs_mode,
        background_traffic=not args.no_background,
        backend="traci" if (args.traci or args.gui) else "libsumo",
        gui=args.gui,
    )
    out = Path(args.runs_dir) / (args.name or f"sim-{Path(sdir).name}")
    policies = [make_policy(n, seed=args.seed) for n in args.policy]  # an unknown name: refused
    env = PatrolEnv(sdir, cfg)
    seeds = [args.seed + k for k in range(args.episodes)]
    options = {"date": args.date} if args.date else None

    def save_map(policy: str, k: int, e: PatrolEnv) -> None:
        if k == 0:
            plot_patrol_map(e, out / f"path_{policy}.png", title=f"{policy} — {e.date} {e.shift}")

    try:
        rows = run_policies(env, policies, seeds=seeds, options=options, on_episode=save_map)
    finally:
        env.close()
    write_rows(rows, out)
    settings = {k: v for k, v in vars(args).items() if k != "func"}
    write_run_info(out, config=settings | {"env": cfg}, seed=args.seed, inputs=[sdir])
    print(f"wrote {out}")
    return 0
