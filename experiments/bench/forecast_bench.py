"""Forecast bench: ST-GCN training time, inference time, and PAI@5 % against the best baseline.

DC 2024, H3 resolution 8 over the city outline (all zones), fit on Jan–Sep,
rolling daily origins over Oct–Dec. Each repeat trains the ST-GCN for the
full 80 epochs (early stopping off for the timing; the best validation epoch
is kept for the forecasts) with its own seed; the baselines are
deterministic and run once. The ratio is measured within each repeat
against the best baseline on the same zones and days; the reported value is
the median over repeats (``PATROL_BENCH_FORECAST_REPEATS``, default 3).
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np

from experiments.bench._common import BenchResult

CITY = "dc"
H3_RES = 8
CRIME_FILE = "dc/crime/dc_crime_incidents_2024.csv.gz"  # under the data folder


def run(*, runs_dir: str | Path, data_dir: str | Path | None) -> Path:
    from experiments.paths import data_dir as resolve
    from forecasting.evaluation.city import Split, load_city
    from forecasting.evaluation.evaluate import (
        baseline_models,
        local_index,
        rolling_forecasts,
        score,
    )
    from forecasting.models.baselines import Frozen, history_view, zone_areas_km2
    from forecasting.models.train import STGCNForecaster, TrainConfig

    res = BenchResult("forecast")
    root = resolve(data_dir)
    if root is None:
        res.add("skipped_no_data", 1.0, "flag")
        return res.write(runs_dir)
    repeats = int(os.environ.get("PATROL_BENCH_FORECAST_REPEATS", "3"))
    split = Split(fit_start="2024-01-01", test_start="2024-10-01", test_end="2025-01-01").as_dict()
    tensor, incidents = load_city(
        CITY,
        [root / CRIME_FILE],
        split=Split(**split),
        data_dir=root,
        h3_res=H3_RES,
        cache_dir=Path(runs_dir) / "forecast" / "cache",
    )
    area = zone_areas_km2(tensor)
    base_rf = rolling_forecasts(
        baseline_models(), tensor, incidents=incidents, log=lambda *_: None, **split
    )
    base_board, _ = score(base_rf, area_km2=area)
    best = base_board.iloc[int(base_board["pai@5%"].to_numpy().argmax())]
    a, s = local_index(tensor, split["fit_start"]), local_index(tensor, split["test_start"])
    train_s, infer_s, ratios, pai5 = [], [], [], []
    for seed in range(repeats):
        model = STGCNForecaster(train=TrainConfig(epochs=80, lr=1e-3, patience=None, seed=seed))
        t0 = time.perf_counter()
        model.fit(history_view(tensor, s, start=a))
        train_s.append(time.perf_counter() - t0)
        hist = history_view(tensor, s)
        t_inf = []
        for _ in range(5):
            t1 = time.perf_counter()
            model.predict(hist, horizon=24)
            t_inf.append(time.perf_counter() - t1)
        infer_s.append(float(np.median(t_inf)))
        rf = rolling_forecasts(
            [Frozen(model)], tensor, incidents=incidents, log=lambda *_: None, **split
        )
        board, _ = score(rf, area_km2=area)
        p = float(board.loc[board["model"] == "stgcn", "pai@5%"].iloc[0])
        pai5.append(p)
        ratios.append(p / float(best["pai@5%"]))
    res.add(
        "stgcn_train_s_80_epochs",
        statistics.median(train_s),
        "s",
        target="<= 600",
        repeats=train_s,
    )
    res.add("stgcn_inference_s_per_day", statistics.median(infer_s), "s", repeats=infer_s)
    res.add(
        "stgcn_pai5_vs_best_baseline",
        statistics.median(ratios),
        "ratio",
        target=">= 1.10",
        repeats=ratios,
    )
    res.add("stgcn_pai5", statistics.median(pai5), "PAI", repeats=pai5)
    res.add(f"best_baseline_pai5[{best['model']}]", float(best["pai@5%"]), "PAI")
    for _, row in base_board.iterrows():
        res.add(f"pai5[{row['model']}]", float(row["pai@5%"]), "PAI")
    res.add("zones", float(tensor.n_zones), "count")
    return res.write(runs_dir)
