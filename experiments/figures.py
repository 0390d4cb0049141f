"""The patrol path over the risk map of one shift (the demo's and `patrol sim run`'s maps)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

from experiments.study_figures import PAGE_WIDTH_IN, page_style  # noqa: E402


def plot_patrol_map(
    env: Any, out: str | Path, *, title: str, trajectory: np.ndarray | None = None
) -> Path:
    """Edges coloured by the shift's mean risk, the patrol's path, stations and incidents."""
    with page_style(**{"axes.grid": False}):
        return _patrol_map(env, Path(out), title=title, trajectory=trajectory)


def _patrol_map(env: Any, out: Path, *, title: str, trajectory: np.ndarray | None) -> Path:
    road = env.road
    risk = env.edge_risk_shift_mean()
    fig, ax = plt.subplots(figsize=(PAGE_WIDTH_IN, PAGE_WIDTH_IN * 0.85))
    segs = list(road.shapes)
    pos = risk[risk > 0]
    norm = LogNorm(vmin=max(float(pos.min()), 1e-6), vmax=float(pos.max())) if pos.size else None
    lc = LineCollection(segs, cmap="inferno_r", norm=norm, linewidths=4.0, zorder=1)
    lc.set_array(np.maximum(risk, norm.vmin if norm and norm.vmin else 0.0))
    ax.add_collection(lc)
    fig.colorbar(lc, ax=ax, shrink=0.7, label="risk: expected weighted incidents / hour")
    traj = env.trajectory() if trajectory is None else trajectory
    if len(traj) > 1:
        pts = traj[:, 1:3]
        path = LineCollection(
            list(np.stack([pts[:-1], pts[1:]], axis=1)),
            cmap="winter",
            linewidths=1.0,
            alpha=0.7,
            zorder=3,
        )
        path.set_array((traj[:-1, 0] - traj[0, 0]) / 3600.0)
        ax.add_collection(path)
        fig.colorbar(path, ax=ax, shrink=0.7, label="patrol path: hours into the shift")
        ax.scatter(pts[0, 0], pts[0, 1], marker="o", s=60, color="#1f77ff", zorder=4, label="start")
    for st in env.scenario.stations:
        j = road.index[st.edge]
        x, y = road.mid_xy[j]
        ax.scatter([x], [y], marker="P", s=120, color="green", zorder=5)
    ax.scatter([], [], marker="P", color="green", label="fuel station")
    inc = env.incidents
    if inc.n:
        caught = env.tracker.caught
        ax.scatter(
            inc.x[~caught],
            inc.y[~caught],
            marker="x",
            s=28,
            color="red",
            zorder=4,
            label="incident (missed)",
        )
        ax.scatter(
            inc.x[caught],
            inc.y[caught],
            marker="*",
            s=90,
            color="lime",
            edgecolor="k",
            zorder=6,
            label="incident (intercepted)",
        )
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x (m, SUMO net coordinates)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(loc="lower left", framealpha=0.85)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
