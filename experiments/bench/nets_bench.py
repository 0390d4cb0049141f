"""`make bench` → runs/bench/nets.json: build seconds per real scenario and env speed on them.

Build seconds: one full ``patrol nets build`` of each scenario (a build is
minutes, so one run each unless ``PATROL_BENCH_BUILD_REPEATS`` asks for
more). Env decisions/s: ``PatrolEnv`` stepping a seeded random policy over the
open *direction* slots (no dwell: a 5-min Koper stop is 300 simulated
seconds in one decision and would make the figure a measure of the policy)
for a fixed number of decisions on dc-downtown and seattle-downtown (with
their background traffic) and on the synthetic city, in this one run,
median of 3 repeats, so the ratios compare like with like.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from experiments.bench._common import BenchResult
from patrol_io.scenario_file import risk_table_paths
from patrol_sim.risk import write_uniform_edge_risk

REAL = ("seattle-downtown", "dc-downtown")
CITY = ("dc-city",)
# A date inside each scenario's date window.
DATES = {"seattle-downtown": "2021-06-01", "dc-downtown": "2024-11-05", "dc-city": "2024-11-05",
         "synthetic": "2024-10-08"}  # fmt: skip
DECISIONS = 60
REPEATS = 3


def _uniform_risk(folder: Path, date: str) -> None:
    """A flat risk table over the bench date when the risk stage has not written one."""
    if not risk_table_paths(folder)["edge_risk"].exists():
        write_uniform_edge_risk(folder, date)


def _decisions_per_s(folder: Path, date: str, *, seed: int) -> tuple[float, int, float]:
    """Decisions per wall second over DECISIONS steps of the DAY shift; and steps, sim s/decision."""
    from patrol_sim.env import PatrolEnv

    env = PatrolEnv(folder, dates=[date], shift="DAY", incidents="none", k_slots=8)
    rng = np.random.default_rng(seed)
    try:
        obs, _ = env.reset(seed=seed)
        t0 = time.perf_counter()
        steps = 0
        sim = 0.0
        for _ in range(DECISIONS):
            valid = np.flatnonzero(obs["action_mask"])
            drive = valid[valid // 2 < env.K]  # direction slots, scan on or off
            obs, _, term, trunc, info = env.step(int(rng.choice(drive if drive.size else valid)))
            steps += 1
            sim += info["elapsed_s"]
            if term or trunc:
                break
        wall = time.perf_counter() - t0
    finally:
        env.close()
    return steps / wall, steps, sim / max(steps, 1)


def run(*, runs_dir: str | Path, data_dir: str | Path | None) -> Path:
    from experiments.paths import data_dir as resolve_data
    from sumo_nets.recipes import build_scenario

    data = resolve_data(data_dir)
    res = BenchResult("nets")
    build_repeats = int(os.environ.get("PATROL_BENCH_BUILD_REPEATS", "1"))
    with tempfile.TemporaryDirectory(prefix="patrol-bench-nets-") as tmp:
        build = Path(tmp)
        folders: dict[str, Path] = {}
        names = ["synthetic", *(REAL + CITY if data is not None else ())]
        for name in names:
            times = []
            for _ in range(build_repeats):
                t0 = time.perf_counter()
                path = build_scenario(name, build=build, data=data, seed=0)
                times.append(time.perf_counter() - t0)
            folders[name] = path.parent
            res.add(f"build_s.{name}", statistics.median(times), "s", repeats=times)
            rep = path.parent / "network_report.json"
            if rep.exists():
                import json

                r = json.loads(rep.read_text())
                res.add(f"junctions.{name}", r["junctions"], "count")
                res.add(f"edges.{name}", r["edges"], "count")
                res.add(f"km_road.{name}", r["km_centreline"], "km")
                res.add(f"vehicles.{name}", r.get("vehicles", 0), "count")
                if "count_fit" in r:
                    res.add(f"geh_lt5_share.{name}", r["count_fit"]["geh_lt5_share"], "share")
        for name in ["synthetic", *(REAL if data is not None else ())]:
            _uniform_risk(folders[name], DATES[name])
        speeds: dict[str, list[float]] = {n: [] for n in folders if n not in CITY}
        sim_per_decision: dict[str, float] = {}
        for rep_i in range(REPEATS):  # interleaved, so drift hits every scenario alike
            for name in speeds:
                dps, _, sim = _decisions_per_s(folders[name], DATES[name], seed=rep_i)
                speeds[name].append(dps)
                sim_per_decision[name] = sim
        for name, vals in speeds.items():
            res.add(f"env_decisions_per_s.{name}", statistics.median(vals), "1/s", repeats=vals)
            res.add(f"sim_s_per_decision.{name}", round(sim_per_decision[name], 2), "s")
        base = statistics.median(speeds["synthetic"])
        for name in REAL:
            if name in speeds:
                res.add(
                    f"env_speed_vs_synthetic.{name}",
                    statistics.median(speeds[name]) / base,
                    "ratio",
                )
    return res.write(runs_dir)
