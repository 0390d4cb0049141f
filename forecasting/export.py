"""Risk export: any forecaster's rolling forecasts as the ``zone_risk`` / ``edge_risk`` tables.

For every local day of the window (inclusive dates, plus the morning tail
the MIDNIGHT shift needs, as :func:`patrol_io.risk_tables.window_hours`),
the model forecasts the day's hours from that day's midnight with the
history before it, as in the evaluation. ``edge_risk`` is then
Σ_z zone_risk · share from the scenario's ``edge_zone`` table, so edge risk
of a zone's edges sums to the zone's risk.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from forecasting.evaluation.evaluate import day_slices, local_index
from forecasting.models.baselines import Forecaster, history_view
from forecasting.space.tensors import HourlyTensor
from patrol_io.risk_tables import (
    check_edge_zone,
    edge_risk_table,
    hourly_table,
    read_risk_table,
    table_path,
    window_hours,
    write_risk_table,
)


class ExportError(ValueError):
    """The window, tensor and edge table do not fit together (the message says how)."""


def zone_risk_forecast(
    model: Forecaster, tensor: HourlyTensor, *, start: str, end: str
) -> pd.DataFrame:
    """``zone_risk`` rows (zone_id, hour_start, risk) for the window's hours."""
    tz = str(tensor.hours.tz)
    hours = window_hours(start, end, tz)
    if hours[0] < tensor.hours[0] + pd.Timedelta(days=28):
        msg = (
            f"window starts {hours[0]}, but the tensor's history begins {tensor.hours[0]}: "
            "a forecast needs at least 28 days of history before the window"
        )
        raise ExportError(msg)
    days = day_slices(hours)
    t_index = pd.DatetimeIndex(tensor.hours)
    risk = np.zeros((len(hours), tensor.n_zones))
    for a, b in days:
        origin = int(np.searchsorted(t_index, hours[a]))
        inside = origin < len(t_index) and t_index[origin] == hours[a]
        if not (inside or hours[a] == last_plus(t_index)):
            msg = (
                f"no history up to {hours[a]} (the tensor ends {tensor.hours[-1]}): "
                "build the tensor through the day before each window day"
            )
            raise ExportError(msg)
        risk[a:b] = model.predict(history_view(tensor, origin), horizon=b - a)
    return hourly_table("zone_risk", np.array(tensor.zone_ids, dtype=object), hours, risk.T)


def last_plus(hours: pd.DatetimeIndex) -> pd.Timestamp:
    """The hour after the last one (where a history that uses all hours ends)."""
    return (hours[-1].tz_convert("UTC") + pd.Timedelta(hours=1)).tz_convert(hours.tz)


def export_risk(
    model: Forecaster,
    tensor: HourlyTensor,
    *,
    start: str,
    end: str,
    edge_zone: pd.DataFrame | str | Path,
    out_dir: str | Path,
    extra: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Write ``zone_risk.parquet`` and ``edge_risk.parquet`` (and a summary) into ``out_dir``."""
    if isinstance(edge_zone, pd.DataFrame):
        source = "edge_zone"
        check_edge_zone(edge_zone, source=source)
    else:
        source = str(edge_zone)
        edge_zone = read_risk_table("edge_zone", edge_zone)
    unknown = sorted(set(edge_zone["zone_id"].astype(str)) - set(tensor.zone_ids))
    if unknown:
        msg = (
            f"{source} names {len(unknown)} zone(s) the tensor lacks (e.g. {unknown[:3]}): "
            "build the tensor on the scenario's zones (`patrol data tensors --scenario-dir`)"
        )
        raise ExportError(msg)
    zr = zone_risk_forecast(model, tensor, start=start, end=end)
    er = edge_risk_table(zr, edge_zone)
    out = Path(out_dir)
    paths = {
        "zone_risk": write_risk_table("zone_risk", zr, table_path(out, "zone_risk")),
        "edge_risk": write_risk_table("edge_risk", er, table_path(out, "edge_risk")),
    }
    summary = {
        "model": model.describe(),
        "window": {"start": start, "end": end},
        "hours": int(zr["hour_start"].nunique()),
        "zones": tensor.n_zones,
        "edges": int(er["edge_id"].nunique()),
        "total_zone_risk": float(zr["risk"].sum()),
        "total_edge_risk": float(er["risk"].sum()),
        **(extra or {}),
    }
    paths["summary"] = out / "forecast_export.json"
    paths["summary"].write_text(json.dumps(summary, indent=2, default=str))
    return paths


def fit_and_export(
    model: Forecaster,
    tensor: HourlyTensor,
    *,
    start: str,
    end: str,
    edge_zone: pd.DataFrame | str | Path,
    out_dir: str | Path,
    fit_start: str | None = None,
    incidents: pd.DataFrame | None = None,
    checkpoint: str | Path | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Fit ``model`` on the tensor's hours before ``start`` (from ``fit_start``), then export.

    The model sees no hour of the window while fitting; ``checkpoint``, when
    given, receives the fitted model (``model.save``) before the export.
    """
    first = local_index(tensor, fit_start) if fit_start else 0
    model.fit(history_view(tensor, local_index(tensor, start), start=first), incidents=incidents)
    if checkpoint is not None:
        model.save(checkpoint)  # type: ignore[attr-defined]
    return export_risk(
        model, tensor, start=start, end=end, edge_zone=edge_zone, out_dir=out_dir, extra=extra
    )
