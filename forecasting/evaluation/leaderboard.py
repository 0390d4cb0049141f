"""An evaluation's outputs: the leaderboard (CSV, Markdown, per shift), the coverage curves,
a sample day's maps and the summary; :func:`evaluate_models` runs the protocol and writes them."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from forecasting.evaluation.city import Split
from forecasting.evaluation.evaluate import (
    RollingForecast,
    best_baseline,
    daily_sums,
    day_slices,
    edge_evaluation,
    rolling_forecasts,
    score,
)
from forecasting.evaluation.metrics import (
    COVERAGES,
    coverage_curve,
)
from forecasting.models.baselines import (
    Forecaster,
    zone_areas_km2,
)
from forecasting.space.tensors import HourlyTensor

CURVE_COVERAGES = np.array([0.005, 0.01, 0.02, 0.03, 0.05, 0.075, 0.10, 0.15, 0.20, 0.30])


def evaluate_models(
    models: Sequence[Forecaster],
    tensor: HourlyTensor,
    incidents: pd.DataFrame,
    *,
    split: Split,
    out_dir: Path,
    target: str = "severity",
    scenario_dir: str | Path | None = None,
    log: Any = print,
    **extra: Any,
) -> tuple[pd.DataFrame, list[Path]]:
    """Rolling-origin forecasts of ``models``, scored; leaderboard, plots and summary in ``out_dir``.

    With ``scenario_dir``, also hit rate and PAI at 5 % of its road length. A
    trained ST-GCN is saved beside the leaderboard (``stgcn.pt``).
    """
    rf = rolling_forecasts(
        models, tensor, incidents=incidents, target=target, log=log, **split.as_dict()
    )
    edge = None
    if scenario_dir is not None:
        edge = edge_evaluation(scenario_dir, tensor, incidents, rf, target=target)
    area = zone_areas_km2(tensor)
    board, shifts = score(rf, area_km2=area, edge_eval=edge)
    paths = write_leaderboard(board, shifts, out_dir)
    paths.append(plot_curves(rf, area, out_dir))
    show = [m for m in ("stgcn", "kde", "mohler") if m in rf.pred][:3] or list(rf.pred)[:2]
    paths.append(plot_sample_day(rf, tensor, out_dir, models=show))
    paths.append(write_summary(board, rf, out_dir, **extra, zones=tensor.n_zones))
    for m in models:
        if m.name == "stgcn" and hasattr(m, "save"):
            paths.append(m.save(out_dir / "stgcn.pt"))
    return board, paths


def write_leaderboard(board: pd.DataFrame, shifts: pd.DataFrame, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "leaderboard.csv", out_dir / "leaderboard.md", out_dir / "by_shift.csv"]
    board.to_csv(paths[0], index=False)
    shifts.to_csv(paths[2], index=False)
    cols = [c for c in board.columns if c not in ("fit_s", "predict_s_per_day")]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in board.iterrows():
        cells = [str(r[c]) if c == "model" else f"{float(r[c]):.4g}" for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Per shift (hit rate / PAI at 5 % of area):", ""]
    lines += ["| model | shift | hit_rate@5% | pai@5% | mae |", "|---|---|---|---|---|"]
    for _, r in shifts.iterrows():
        lines.append(
            f"| {r['model']} | {r['shift']} | {r['hit_rate@5%']:.4g} | {r['pai@5%']:.4g} | "
            f"{r['mae']:.4g} |"
        )
    paths[1].write_text("\n".join(lines) + "\n")
    return paths


def plot_curves(rf: RollingForecast, area_km2: np.ndarray, out_dir: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    days = day_slices(rf.hours)
    actual = daily_sums(rf.actual, days)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, pred in rf.pred.items():
        p = daily_sums(pred, days)
        hr = np.zeros(len(CURVE_COVERAGES))
        tot = actual.sum()
        for d in range(len(days)):
            if actual[d].sum() > 0:
                hr += coverage_curve(p[d], actual[d], area_km2, coverages=list(CURVE_COVERAGES)) * (
                    actual[d].sum() / tot
                )
        style = "-" if name == "stgcn" else "--"
        ax1.plot(100 * CURVE_COVERAGES, hr, style, marker="o", ms=3, label=name)
        ax2.plot(100 * CURVE_COVERAGES, hr / CURVE_COVERAGES, style, marker="o", ms=3, label=name)
    ax1.plot(100 * CURVE_COVERAGES, CURVE_COVERAGES, ":", color="grey", label="random")
    ax1.set(xlabel="area flagged (%)", ylabel="hit rate", title="Hit rate vs coverage")
    ax2.set(xlabel="area flagged (%)", ylabel="PAI", title="PAI vs coverage")
    ax1.legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "coverage_curves.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_sample_day(
    rf: RollingForecast,
    tensor: HourlyTensor,
    out_dir: Path,
    *,
    models: Sequence[str],
    day: int | None = None,
) -> Path:
    """Forecast vs actual maps of one test day (hexagons when zones are H3 cells)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    days = day_slices(rf.hours)
    actual = daily_sums(rf.actual, days)
    d = int(np.argmax(actual.sum(axis=1))) if day is None else day
    polys = _zone_polygons(tensor)
    panels = [("actual", actual[d])] + [(m, daily_sums(rf.pred[m], days)[d]) for m in models]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 4.4))
    for ax, (title, values) in zip(np.atleast_1d(axes), panels, strict=True):
        vmax = float(np.quantile(values, 0.995)) or 1.0
        if polys is not None:
            coll = PolyCollection(polys, array=values, cmap="magma_r", edgecolors="none")
            coll.set_clim(0, vmax)
            ax.add_collection(coll)
            ax.autoscale_view()
        else:
            ax.scatter(tensor.zone_lon, tensor.zone_lat, c=values, s=8, cmap="magma_r", vmax=vmax)
        ax.set_title(f"{title}\n{rf.hours[days[d][0]].date()}")
        ax.set_aspect(1.3)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path = out_dir / "sample_day_maps.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _zone_polygons(tensor: HourlyTensor) -> list[np.ndarray] | None:
    try:
        import h3

        return [np.array([(lo, la) for la, lo in h3.cell_to_boundary(z)]) for z in tensor.zone_ids]
    except Exception:
        return None


def write_summary(board: pd.DataFrame, rf: RollingForecast, out_dir: Path, **extra: Any) -> Path:
    best = best_baseline(board) if "stgcn" in set(board["model"]) else None
    summary: dict[str, Any] = {
        "test_start": str(rf.hours[0]),
        "test_end": str(rf.hours[-1]),
        "test_days": len(day_slices(rf.hours)),
        "models": rf.described,
        **extra,
    }
    if best is not None:
        st = board.set_index("model")
        summary["best_baseline"] = best
        for c in COVERAGES:
            k = f"pai@{round(c * 100)}%"
            best_k = best_baseline(board, metric=k)
            summary[f"stgcn_{k}_vs_best_baseline"] = float(st.loc["stgcn", k] / st.loc[best_k, k])
            summary[f"best_baseline_{k}"] = best_k
    path = out_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, default=str))
    return path
