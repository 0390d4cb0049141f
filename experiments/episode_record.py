"""One evaluated shift as the files the maps are drawn from (``experiments.study_files``).

The figures and the interactive maps are a function of an experiment folder's
CSVs; this writes the part of them that only the environment knows after an
episode: the roads with their risk, the patrol's path and the shift's incidents.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments import study_files as sf

PATH_EVERY_S = 20.0  # the path is kept every 20 s of the shift: ~1 500 points, not 10 000


def _shape(points: np.ndarray) -> str:
    return ";".join(f"{x:.1f} {y:.1f}" for x, y in np.asarray(points, dtype=float))


def record_episode(
    env: Any, folder: str | Path, *, scenario: str, policy: str, run_seed: int
) -> None:
    """Append the finished episode of ``env`` to paths.csv and incidents.csv; the roads once.

    Call it after the episode ends, before the next ``reset`` (it reads the env's
    trajectory and interception tracker).
    """
    folder = Path(folder)
    edges = folder / sf.EDGES_FILE
    known = set(pd.read_csv(edges, usecols=["scenario"])["scenario"]) if edges.is_file() else set()
    if scenario not in known:
        risk = env.edge_risk_shift_mean()
        sf.write_rows(edges, sf.EDGE_COLUMNS, [
            {"scenario": scenario, "edge_id": e, "risk": float(risk[i]), "shape": _shape(s)}
            for i, (e, s) in enumerate(zip(env.road.ids, env.road.shapes, strict=True))
        ])  # fmt: skip
    date = str(env.date)
    key = {"scenario": scenario, "policy": policy, "run_seed": run_seed, "date": date}
    traj = env.trajectory()
    t0 = float(traj[0, 0]) if len(traj) else 0.0
    keep = np.unique(np.searchsorted(traj[:, 0], np.arange(t0, traj[-1, 0], PATH_EVERY_S)))
    keep = np.append(keep, len(traj) - 1) if len(traj) else keep
    sf.write_rows(folder / sf.PATHS_FILE, sf.PATH_COLUMNS, [
        {**key, "t_h": round((t - t0) / 3600.0, 4), "x": round(x, 1), "y": round(y, 1)}
        for t, x, y in traj[keep]
    ])  # fmt: skip
    inc, caught = env.incidents, env.tracker.caught
    sf.write_rows(folder / sf.INCIDENTS_FILE, sf.INCIDENT_COLUMNS, [
        {**key, "t_h": round((float(inc.t[i]) - t0) / 3600.0, 4),
         "x": round(float(inc.x[i]), 1), "y": round(float(inc.y[i]), 1), "intercepted": bool(caught[i])}
        for i in range(inc.n)
    ])  # fmt: skip


def record_zone_hours(zone_risk: str | Path, folder: str | Path, *, scenario: str) -> Path:
    """zone_hours.csv: the mean of a ``zone_risk`` table per zone and local hour of day."""
    from patrol_io.risk_tables import read_risk_table

    zr = read_risk_table("zone_risk", zone_risk)
    hour = pd.DatetimeIndex(zr["hour_start"]).hour
    mean = zr.assign(hour=hour).groupby(["zone_id", "hour"], as_index=False)["risk"].mean()
    rows: list[dict[str, Any]] = [{"scenario": scenario, **r} for r in mean.to_dict("records")]
    return sf.write_rows(Path(folder) / sf.ZONE_HOURS_FILE, sf.ZONE_HOUR_COLUMNS, rows)
