"""The end-to-end demo (`patrol demo run`, `make run`) on a fresh machine, with no data.

synthetic city → synthetic incident log (DC MPD schema, Hawkes) → ingest →
zones, snapping, edge shares → ST-GCN forecast fitted on Jan–Sep → zone and
edge risk for the scenario's October window →
a short Double DQN training → baseline policies and the DDQN on the same
three October shifts, replaying the held-out incidents → per-shift metrics,
their means with 95 % CIs, maps, a bar chart and the learning curve under runs/demo/.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from agents.baselines import make_policy
from agents.demo_agent import DEMO_SHIFTS, train_demo_agent
from agents.results import mean_ci
from experiments.figures import plot_patrol_map
from experiments.paths import data_dir, scenario_dir
from experiments.patrol_runs import run_policies, write_rows
from experiments.report import write_report
from experiments.runinfo import write_run_info
from experiments.study_figures import METRIC_WORDS, policy_bars
from patrol_io.scenario_file import is_built, read_scenario_file, risk_table_paths, scenario_file
from patrol_sim.env import EnvConfig, PatrolEnv
from sumo_nets.recipes import build_scenario, load_recipe

DEMO_POLICIES = ["greedy", "idleness", "fixed-loop", "random"]
FIT_START, FIT_END = "2024-01-01", "2024-09-30"  # the history the risk stages fit on
EVAL_SHIFTS = 3  # every policy on the same first days of the window: a mean with a CI
# the page's table: these metrics, named in words, mean ± 95 % CI over the shifts
TABLE_KEYS = ["reward", "risk_covered", "risk_covered_per_km", "intercepted", "incidents",
              "idleness_top_avg_min", "idleness_top_worst_min", "km", "fuel_l"]  # fmt: skip
BAR_KEYS = ["reward", "risk_covered", "intercepted", "idleness_top_avg_min", "km", "fuel_l"]


def _stage(msg: str) -> float:
    print(f"[demo] {msg}", flush=True)
    return time.perf_counter()


def _risk_stage(sdir: Path, data: Path, seed: int) -> Path | None:
    """Synthetic incidents → ingest → risk tables; returns the held-out incidents file."""
    try:
        from forecasting.pipeline import risk_from_incidents, synthetic_incidents_for_scenario
    except ModuleNotFoundError:
        return None  # forecasting not installed: keep the planted risk

    window = read_scenario_file(sdir)["date_window"]
    paths = synthetic_incidents_for_scenario(
        sdir,
        start=FIT_START,
        end=str(window["end"]),
        seed=seed,
        out_csv=data / "synthetic_crime_incidents_2024.csv",
        incidents_parquet=data / "incidents.parquet",
        planted_hotspots=load_recipe("synthetic")["hotspots"],  # the log matches the planted risk
    )
    risk_from_incidents(sdir, paths["incidents"], fit_start=FIT_START, fit_end=FIT_END)
    return paths["incidents"]


def _forecast_stage(sdir: Path, incidents: Path, data: Path, seed: int) -> dict[str, Path]:
    """ST-GCN fitted on Jan–Sep → zone_risk and edge_risk of the scenario's window (risk/)."""
    from forecasting.export import fit_and_export
    from forecasting.models.train import STGCNForecaster, TrainConfig
    from forecasting.pipeline import tensors_from_incidents
    from forecasting.space.tensors import HourlyTensor
    from sumo_nets.zone_polys import refresh_zone_polygons

    doc = read_scenario_file(sdir)
    start, end = str(doc["date_window"]["start"]), str(doc["date_window"]["end"])
    tpath = tensors_from_incidents(
        incidents, out=data / "tensor.npz", start=FIT_START, end=end, scenario_dir=sdir
    )
    tables = risk_table_paths(sdir, doc)
    paths = fit_and_export(
        STGCNForecaster(train=TrainConfig(seed=seed)), HourlyTensor.load(tpath),
        start=start, end=end, edge_zone=tables["edge_zone"], out_dir=tables["zone_risk"].parent,
        checkpoint=data / "stgcn.pt", extra={"checkpoint": str(data / "stgcn.pt")},
    )  # fmt: skip
    refresh_zone_polygons(sdir)  # sumo-gui shows the forecast's zones
    return paths


def run_demo(
    *,
    scenario: str = "synthetic",
    runs_dir: str | Path = "runs",
    build_dir: str | Path | None = None,
    seed: int = 0,
    shift: str = EnvConfig.shift,
    shifts: int = EVAL_SHIFTS,
    rebuild: bool = False,
) -> dict[str, Any]:
    """Build (if needed), make the risk, run the baseline policies; write ``<runs_dir>/demo``.

    Returns per policy the mean over the ``shifts`` evaluated shifts of reward, risk
    covered, interceptions and km.
    """
    t_all = time.perf_counter()
    out = Path(runs_dir) / "demo"
    out.mkdir(parents=True, exist_ok=True)
    sdir = scenario_dir(scenario, build_dir)
    if rebuild or not is_built(sdir):
        t = _stage(f"building scenario {scenario} into {sdir}")
        build_scenario(scenario, build=build_dir, data=data_dir(None), seed=seed)
        print(f"[demo]   built in {time.perf_counter() - t:.1f} s")
    incidents = None
    if scenario == "synthetic":
        t = _stage("synthetic incidents → ingest → risk tables (fit Jan–Sep 2024)")
        incidents = _risk_stage(sdir, out / "data", seed)
        print(f"[demo]   done in {time.perf_counter() - t:.1f} s")
        if incidents is not None:
            t = _stage("ST-GCN forecast (fit Jan–Sep) → zone and edge risk for the window")
            _forecast_stage(sdir, incidents, out / "data", seed)
            print(f"[demo]   done in {time.perf_counter() - t:.1f} s")
    cfg = EnvConfig(
        shift=shift,
        incidents="replay" if incidents else "sample",
        incidents_file=str(incidents) if incidents else None,
    )
    env = PatrolEnv(sdir, cfg)
    policies = [make_policy(n, seed=seed) for n in DEMO_POLICIES]
    t = _stage(f"Double DQN: {DEMO_SHIFTS} training shifts on empty roads")
    agent, curve = train_demo_agent(sdir, out / "ddqn", seed=seed)
    print(f"[demo]   trained in {time.perf_counter() - t:.1f} s")
    policies.append(agent)
    names = [p.name for p in policies]
    dates = [d.isoformat() for d in env.dates[:shifts]]
    _stage(f"{len(policies)} policies, the same {len(dates)} {shift} shifts each: {dates}")

    def save_map(policy: str, k: int, e: PatrolEnv) -> None:
        if k == 0:  # one map per policy: the first shift's
            plot_patrol_map(
                e, out / f"path_{policy}.png", title=f"{policy} patrol — {e.date} {e.shift}"
            )

    try:
        rows = run_policies(
            env, policies, seeds=[seed + k for k in range(len(dates))],
            episode_options=[{"date": d} for d in dates], on_episode=save_map,
        )  # fmt: skip
    finally:
        env.close()
    write_rows(rows, out)
    policy_bars(rows, out / "policies.png", keys=BAR_KEYS)
    write_run_info(
        out,
        config={"scenario": str(sdir), "policies": names, "env": cfg, "dates": dates},
        seed=seed,
        inputs=[scenario_file(sdir), risk_table_paths(sdir)["edge_risk"].parent],
        extra={"wall_s": time.perf_counter() - t_all},
    )
    page = write_demo_page(out, rows, scenario=scenario, shift=shift, dates=dates, curve=curve)
    print(f"[demo] report: {page}")
    print(f"[demo] wrote {out} in {time.perf_counter() - t_all:.0f} s")
    means = mean_rows(rows, ["reward", "risk_covered", "intercepted", "incidents", "km"], pm=False)
    return {r.pop("policy"): r for r in means}


def write_demo_page(
    out: Path,
    rows: list[dict[str, Any]],
    *,
    scenario: str,
    shift: str,
    dates: list[str],
    curve: Path,
) -> Path:
    """index.html: the per-policy means ± CI over the shifts, the bars, the maps, the curve.

    The figures are those ``run_demo`` draws beside it (policies.png, path_<policy>.png).
    """
    names = list(dict.fromkeys(r["policy"] for r in rows))
    return write_report(
        out,
        title=f"Patrol demo — {scenario}, {len(dates)} {shift} shifts from {dates[0]}",
        intro=(
            "Baseline patrol policies and a Double DQN trained for "
            f"{DEMO_SHIFTS} shifts (a pipeline check, not a trained patrol: docs/agents.md), "
            f"each on the same {len(dates)} shifts ({', '.join(dates)}) in SUMO traffic; risk "
            "forecast by the ST-GCN fitted on Jan–Sep 2024 of the synthetic incident log; "
            "each day's incidents replayed. Each cell: the mean over the shifts ± the "
            "half-width of its 95 % Student-t interval."
        ),
        rows=mean_rows(rows, TABLE_KEYS),
        columns=["policy"] + [METRIC_WORDS[k] for k in TABLE_KEYS],
        figures=[("policies.png", f"metrics by policy: mean over {len(dates)} shifts, 95 % CI")]
        + [(f"path_{p}.png", f"{p}: patrol path of {dates[0]} over the risk map") for p in names]
        + [(str(curve.relative_to(out)), "Double DQN: reward per training shift")],
        wide=["policies.png"],
        notes=["episodes.csv and metrics.json hold every shift's numbers; run.json the "
               "provenance."],
    )  # fmt: skip


def plus_minus(mean: float, half: float) -> str:
    """ "mean ± half", the half-width to 2 significant digits and the mean to the same place."""
    if half <= 0:  # one shift, or identical shifts
        places = 1 if abs(mean) >= 10 else 3
    else:
        places = max(0, 1 - math.floor(math.log10(half)))
    return f"{mean:,.{places}f} ±\u00a0{half:,.{places}f}"  # a line breaks before the ±, not after


def mean_rows(rows: list[dict[str, Any]], keys: list[str], *, pm: bool = True) -> list[dict]:
    """One row per policy: each metric's mean over its shifts, as "mean ± CI" (``pm``) or a number.

    The keys of a ``pm`` row are the metrics' names in words (the page's columns).
    """
    out = []
    for name in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == name]
        row: dict[str, Any] = {"policy": name}
        for k in keys:
            mean, half = mean_ci([float(r[k] or 0.0) for r in mine])
            if pm:
                row[METRIC_WORDS[k]] = plus_minus(mean, half)
            else:
                row[k] = mean
        out.append(row)
    return out
