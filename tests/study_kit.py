"""A small experiment folder as `patrol experiments run` writes it, for the report's tests.

Every file goes through ``experiments.study_files``; the numbers are seeded draws
shaped like the study's (learners improving over shifts, reward falling with noise),
the map's shift is a real episode of the crossroads env recorded by
``experiments.episode_record``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments import study_files as sf
from experiments.episode_record import record_episode
from experiments.patrol_runs import run_episode

LEARNERS = ["ddqn", "ppo"]
HEURISTICS = ["risk-tour", "random"]
CITIES = ["crossroads", "crossroads-b"]


def _episode_rows(rng: np.random.Generator) -> list[dict]:
    rows = []
    for trained_on in CITIES:
        for city in CITIES:
            for noise in (0.0, 0.5, 1.0):
                for forecaster in ("stgcn", "uniform") if noise == 0.0 else ("stgcn",):
                    for policy in LEARNERS + HEURISTICS:
                        if policy in HEURISTICS and trained_on != city:
                            continue
                        for run_seed in range(3) if policy in LEARNERS else (0,):
                            for ep in range(4):
                                base = 40.0 + 10 * (policy == "ppo") - 15 * noise
                                base -= 8 * (trained_on != city) + 5 * (forecaster == "uniform")
                                rows.append({
                                    "trained_on": trained_on, "scenario": city, "traffic": "none",
                                    "noise": noise, "forecaster": forecaster,
                                    "algo": policy, "run_seed": run_seed, "policy": policy,
                                    "episode": ep, "seed": ep, "date": f"2024-10-0{ep + 1}",
                                    "shift": "EVENING", "reward": base + rng.normal(0, 3),
                                    "risk_covered": base / 10 + rng.normal(0, 0.3),
                                    "intercepted": int(rng.poisson(2 + base / 20)),
                                    "incidents": 9, "km": 80 + rng.normal(0, 5),
                                })  # fmt: skip
    return rows


def study_folder(runs_dir: Path, env=None, *, name: str = "study") -> Path:
    """``runs_dir/experiments/<name>/``: CSVs, summary.json, no figures yet; with ``env``
    (a PatrolEnv with incidents) one greedy shift of it recorded for the maps."""
    from agents.baselines import make_policy

    rng = np.random.default_rng(0)
    folder = sf.experiment_dir(runs_dir, name)
    folder.mkdir(parents=True, exist_ok=True)
    curves = [
        {"scenario": city, "policy": algo, "algo": algo, "seed": seed, "shift": shift,
         "reward": 30 * (1 - np.exp(-shift / 8)) + 5 * (algo == "ppo") + rng.normal(0, 4)}
        for city in CITIES for algo in LEARNERS for seed in range(3) for shift in range(25)
    ]  # fmt: skip
    sf.write_rows(folder / sf.CURVES_FILE, sf.CURVE_COLUMNS, curves)
    episodes = _episode_rows(rng)
    from experiments.patrol_runs import EPISODE_COLUMNS

    sf.write_rows(folder / sf.EPISODES_FILE, sf.EPISODE_KEYS + EPISODE_COLUMNS,
                  [{c: r.get(c, 0) for c in sf.EPISODE_KEYS + EPISODE_COLUMNS} for r in episodes])  # fmt: skip
    crime = rng.dirichlet(np.ones(8))
    fairness = [
        {"scenario": city, "policy": p, "algo": p, "run_seed": 0, "episode": 0, "zone_kind": "ward",
         "zone_id": f"W{z + 1}", "patrol_s": 28_800 * share, "patrol_share": share,
         "crime": 100 * crime[z], "crime_share": crime[z], "low_income": ""}
        for city in CITIES for p in LEARNERS + HEURISTICS
        for z, share in enumerate(rng.dirichlet(crime * (5 if p == "ppo" else 1.5) + 0.1))
    ]  # fmt: skip
    sf.write_rows(folder / sf.FAIRNESS_FILE, sf.FAIRNESS_COLUMNS, fairness)
    sf.write_rows(folder / sf.ZONE_HOURS_FILE, sf.ZONE_HOUR_COLUMNS, [
        {"scenario": city, "zone_id": f"W{z + 1}", "hour": h,
         "risk": (z + 1) * (1.2 + np.sin((h - 20) / 24 * 2 * np.pi))}
        for city in CITIES for z in range(8) for h in range(24)
    ])  # fmt: skip
    if env is not None:
        run_episode(env, make_policy("greedy", seed=0), seed=0)
        record_episode(env, folder, scenario=CITIES[0], policy="greedy", run_seed=0)
    (folder / "table.md").write_text(
        "| policy | reward | risk covered / shift |\n|---|---|---|\n"
        + "".join(
            f"| {p} | {40 + i:.1f} ± 2.0 | {4 + i / 10:.2f} ± 0.20 |\n"
            for i, p in enumerate(LEARNERS + HEURISTICS)
        )  # fmt: skip
    )
    sf.write_summary(folder, sf.Summary(
        experiment=name, title="DDQN vs PPO (test folder)", budget="quick",
        command=f"patrol experiments run {name} --budget quick", seeds=[0, 1, 2],
        scenarios=CITIES, dates={"train": ["2024-09-01", "2024-09-30"], "eval": ["2024-10-01"]},
        traffic={"crossroads": "train none, evaluate replay",
                 "crossroads-b": "train none, evaluate none"}, wall_s=12.5, tables=["table.md"],
        claims=[
            sf.Claim(claim="PPO earns more reward than DDQN", study="t(9) = 18.27, p < 1e-4",
                     measured="t(2) = 4.1, p = 0.05", verdict="agrees"),
            sf.Claim(claim="DDQN retains 86.3 % across cities", study="86.3 %",
                     measured="71 % [60, 82]", verdict="disagrees"),
        ],
        notes=["a test folder: seeded numbers, one real crossroads shift on the map"],
    ))  # fmt: skip
    return folder


def fake_city_dirs(cfg, budget: str, root: Path) -> dict[str, Path]:
    """Each city's scenario folder under ``root``, and the incidents file its budget names."""
    for c in cfg.budget(budget).cities:
        if c.incidents:
            (root / c.incidents).parent.mkdir(parents=True, exist_ok=True)
            (root / c.incidents).touch()
    return {c.scenario: root / c.scenario for c in cfg.budget(budget).cities}
