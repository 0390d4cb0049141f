"""Running policies through episodes and writing what happened (CSV, JSON, maps)."""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tqdm import tqdm

if TYPE_CHECKING:  # light: the sweep reads the evaluation folder's file names from here
    from agents.baselines import Policy
    from patrol_sim.env import PatrolEnv

EPISODE_COLUMNS = [
    "policy", "episode", "seed", "date", "shift", "reward", "risk_covered", "scored_risk_covered",
    "risk_covered_per_km", "intercepted", "incidents", "idleness_top_avg_min", "idleness_top_worst_min", "km", "fuel_l",
    "refuels", "first_hotspot_min", "decisions", "dwells", "scans", "invalid_actions", "teleports",
    "reinsertions", "stuck_events", "ran_dry", "sim_hours", "wall_s",
]  # fmt: skip


# where each evaluated episode's patrol spent its time and where its incidents were (the
# fairness experiment's inputs), one file each beside episodes.csv: written by evaluate_run
EDGE_TIME_FILE = "edge_time.csv"
EDGE_TIME_COLUMNS = ["policy", "episode", "edge_id", "seconds"]
EPISODE_INCIDENTS_FILE = "episode_incidents.csv"
EPISODE_INCIDENT_COLUMNS = ["policy", "episode", "x", "y", "severity"]


def run_episode(
    env: PatrolEnv, policy: Policy, *, seed: int | None, options: dict[str, Any] | None = None
) -> dict[str, Any]:
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed, options=options)
    policy.reset(env)
    done = "episode" in info
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs, env))
        done = terminated or truncated
    metrics = dict(info["episode"])
    metrics["wall_s"] = time.perf_counter() - t0
    return metrics


def run_policies(
    env: PatrolEnv,
    policies: list[Policy],
    *,
    seeds: list[int],
    options: dict[str, Any] | None = None,
    episode_options: Sequence[dict[str, Any]] | None = None,
    on_episode: Callable[[str, int, PatrolEnv], None] | None = None,
) -> list[dict[str, Any]]:
    """Every policy on the same seeded episodes (same dates, traffic and incidents).

    ``episode_options[k]`` adds to ``options`` for episode k (e.g. its date).
    """
    if episode_options is not None and len(episode_options) != len(seeds):
        msg = f"{len(episode_options)} episode_options for {len(seeds)} seeds: give one per seed"
        raise ValueError(msg)
    rows = []
    bar = tqdm(total=len(policies) * len(seeds), desc="episodes", unit="shift")
    for policy in policies:
        for k, seed in enumerate(seeds):
            extra = episode_options[k] if episode_options is not None else {}
            m = run_episode(env, policy, seed=seed, options={**(options or {}), **extra})
            rows.append({"policy": policy.name, "episode": k, "seed": seed, **m})
            if on_episode is not None:
                on_episode(policy.name, k, env)
            bar.set_postfix(policy=policy.name, reward=f"{m['reward']:.1f}")
            bar.update()
    bar.close()
    return rows


def write_rows(rows: list[dict[str, Any]], out_dir: Path) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "episodes.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    json_path = out_dir / "metrics.json"
    json_path.write_text(json.dumps(rows, indent=2, default=float))
    return csv_path, json_path


def append_places(
    policy: str, episode: int, edge_seconds: dict[str, float],
    incident_points: list[tuple[float, float, float]], out_dir: Path,
) -> None:  # fmt: skip
    """Append one episode's seconds per edge and incident points to the evaluation folder
    (the header on creation): an evaluation starting over removes the files first."""
    key = {"policy": policy, "episode": episode}
    for name, columns, rows in (
        (EDGE_TIME_FILE, EDGE_TIME_COLUMNS,
         [{**key, "edge_id": e, "seconds": round(s, 3)} for e, s in edge_seconds.items()]),
        (EPISODE_INCIDENTS_FILE, EPISODE_INCIDENT_COLUMNS,
         [{**key, "x": round(x, 2), "y": round(y, 2), "severity": w}
          for x, y, w in incident_points]),
    ):  # fmt: skip
        path = out_dir / name
        new = not path.is_file()
        with path.open("a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns)
            if new:
                w.writeheader()
            w.writerows(rows)
