"""`patrol demo run` — what `make run` does on a fresh machine, with no data.

synthetic city → synthetic incident log (DC MPD schema, Hawkes) → ingest →
zones, snapping, edge shares → ST-GCN forecast fitted on Jan–Sep → zone and
edge risk for the scenario's October window →
baseline policies for one shift each, replaying the held-out October
incidents → metrics, maps and a bar chart under runs/demo/.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from agents.baselines import make_policy
from experiments.commands.nets import build_scenario
from experiments.figures import plot_patrol_map, plot_policy_bars
from experiments.paths import scenario_dir
from experiments.patrol_runs import run_policies, write_rows
from experiments.report import write_report
from experiments.runinfo import write_run_info
from patrol_sim.env import EnvConfig, PatrolEnv

DEMO_POLICIES = ["greedy", "idleness", "fixed-loop", "random"]


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("run", help="the end-to-end demo on the synthetic city")
    p.add_argument("--scenario", default="synthetic")
    p.add_argument("--runs-dir", default="runs")
    p.add_argument("--build-dir", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shift", default="EVENING", choices=["DAY", "EVENING", "MIDNIGHT"])
    p.add_argument("--rebuild", action="store_true", help="rebuild the scenario even if present")
    p.set_defaults(func=_run)


def _stage(msg: str) -> float:
    print(f"[demo] {msg}", flush=True)
    return time.perf_counter()


def _risk_stage(sdir: Path, data: Path, seed: int) -> Path | None:
    """Synthetic incidents → ingest → risk tables; returns the held-out incidents file."""
    try:
        from forecasting.pipeline import risk_from_incidents, synthetic_incidents_for_scenario
    except ModuleNotFoundError:
        return None  # forecasting not installed: keep the planted risk
    import yaml

    from experiments.commands.nets import load_recipe

    window = yaml.safe_load((sdir / "scenario.yaml").read_text())["date_window"]
    paths = synthetic_incidents_for_scenario(
        sdir,
        start="2024-01-01",
        end=str(window["end"]),
        seed=seed,
        out_csv=data / "synthetic_crime_incidents_2024.csv",
        incidents_parquet=data / "incidents.parquet",
        planted_hotspots=load_recipe("synthetic")["hotspots"],  # the log matches the planted risk
    )
    risk_from_incidents(sdir, paths["incidents"], fit_start="2024-01-01", fit_end="2024-09-30")
    return paths["incidents"]


def _forecast_stage(sdir: Path, incidents: Path, data: Path, seed: int) -> dict[str, Path]:
    """ST-GCN fitted on Jan–Sep → zone_risk and edge_risk of the scenario's window (risk/)."""
    import yaml

    from forecasting.baselines import history_view
    from forecasting.evaluate import local_index
    from forecasting.export import export_risk
    from forecasting.pipeline import tensors_from_incidents
    from forecasting.tensors import HourlyTensor
    from forecasting.train import STGCNForecaster, TrainConfig
    from sumo_nets.zone_polys import refresh_zone_polygons

    window = yaml.safe_load((sdir / "scenario.yaml").read_text())["date_window"]
    start, end = str(window["start"]), str(window["end"])
    tpath = tensors_from_incidents(
        incidents, out=data / "tensor.npz", start="2024-01-01", end=end, scenario_dir=sdir
    )
    tensor = HourlyTensor.load(tpath)
    model = STGCNForecaster(train=TrainConfig(seed=seed))
    model.fit(history_view(tensor, local_index(tensor, start)))
    model.save(data / "stgcn.pt")
    paths = export_risk(
        model, tensor, start=start, end=end, edge_zone=sdir / "risk" / "edge_zone.parquet",
        out_dir=sdir / "risk", extra={"checkpoint": str(data / "stgcn.pt")},
    )  # fmt: skip
    refresh_zone_polygons(sdir)  # sumo-gui shows the forecast's zones
    return paths


def _run(args: argparse.Namespace) -> int:
    t_all = time.perf_counter()
    out = Path(args.runs_dir) / "demo"
    out.mkdir(parents=True, exist_ok=True)
    sdir = scenario_dir(args.scenario, args.build_dir)
    if args.rebuild or not (sdir / "scenario.yaml").exists():
        t = _stage(f"building scenario {args.scenario} into {sdir}")
        build_scenario(args.scenario, build=args.build_dir, seed=args.seed)
        print(f"[demo]   built in {time.perf_counter() - t:.1f} s")
    incidents = None
    if args.scenario == "synthetic":
        t = _stage("synthetic incidents → ingest → risk tables (fit Jan–Sep 2024)")
        incidents = _risk_stage(sdir, out / "data", args.seed)
        print(f"[demo]   done in {time.perf_counter() - t:.1f} s")
        if incidents is not None:
            t = _stage("ST-GCN forecast (fit Jan–Sep) → zone and edge risk for the window")
            _forecast_stage(sdir, incidents, out / "data", args.seed)
            print(f"[demo]   done in {time.perf_counter() - t:.1f} s")
    cfg = EnvConfig(
        shift=args.shift,
        incidents="replay" if incidents else "sample",
        incidents_file=str(incidents) if incidents else None,
    )
    env = PatrolEnv(sdir, cfg)
    policies = [make_policy(n, seed=args.seed) for n in DEMO_POLICIES]
    date = env.dates[0].isoformat()
    _stage(f"{len(policies)} baseline policies, one {args.shift} shift each on {date}")

    def save_map(policy: str, k: int, e: PatrolEnv) -> None:
        plot_patrol_map(
            e, out / f"path_{policy}.png", title=f"{policy} patrol — {e.date} {e.shift}"
        )

    try:
        rows = run_policies(
            env, policies, seeds=[args.seed], options={"date": date}, on_episode=save_map
        )
    finally:
        env.close()
    write_rows(rows, out)
    plot_policy_bars(
        rows, out / "policies.png",
        keys=["reward", "risk_covered", "intercepted", "idleness_top_avg_min", "km"],
    )  # fmt: skip
    write_run_info(
        out,
        config={"scenario": str(sdir), "policies": DEMO_POLICIES, "env": cfg, "date": date},
        seed=args.seed,
        inputs=[sdir / "scenario.yaml", sdir / "risk"],
        extra={"wall_s": time.perf_counter() - t_all},
    )
    page = write_report(
        out,
        title=f"Patrol demo — {args.scenario}, {date} {args.shift}",
        intro=(
            "Baseline patrol policies for one shift in SUMO traffic; risk forecast by the "
            "ST-GCN fitted on Jan–Sep 2024 of the synthetic incident log; the day's "
            "incidents replayed."
        ),
        rows=rows,
        columns=["policy", "reward", "risk_covered", "risk_covered_per_km", "intercepted",
                 "incidents", "idleness_top_avg_min", "idleness_top_worst_min", "km",
                 "fuel_l", "decisions", "wall_s"],
        figures=[("policies.png", "metrics by policy")]
        + [(f"path_{p}.png", f"{p}: patrol path over the risk map") for p in DEMO_POLICIES],
        notes=["episodes.csv and metrics.json hold these numbers; run.json the provenance."],
    )  # fmt: skip
    print(f"[demo] report: {page}")
    summary = {
        r["policy"]: {k: r[k] for k in ("reward", "risk_covered", "intercepted", "incidents", "km")}
        for r in rows
    }
    print(json.dumps(summary, indent=1, default=float))
    print(f"[demo] wrote {out} in {time.perf_counter() - t_all:.0f} s")
    return 0
