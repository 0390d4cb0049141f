"""Hit rate and (pooled over days) PAI equal hand-computed values; errors and deviance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forecasting.evaluation.metrics import (
    daily_ranking_scores,
    hit_rate,
    mae,
    poisson_deviance,
    rmse,
)


def test_hit_rate_equal_areas() -> None:
    pred = np.array([4.0, 3.0, 2.0, 1.0])
    actual = np.array([1.0, 0.0, 2.0, 1.0])  # 4 crimes
    assert hit_rate(pred, actual, coverage=0.25) == pytest.approx(0.25)  # zone 0 only
    assert hit_rate(pred, actual, coverage=0.5) == pytest.approx(0.25)  # zones 0, 1
    # 62.5 % of the area = zones 0, 1 and half of zone 2: (1 + 0 + 2/2) / 4
    assert hit_rate(pred, actual, coverage=0.625) == pytest.approx(0.5)
    assert hit_rate(pred, actual, coverage=1.0) == pytest.approx(1.0)


def test_hit_rate_ranks_by_density_when_areas_differ() -> None:
    pred = np.array([2.0, 1.0, 3.0])
    size = np.array([1.0, 1.0, 2.0])  # densities 2, 1, 1.5: order 0, 2, 1
    actual = np.array([3.0, 1.0, 4.0])  # 8 crimes
    # half the area (2 of 4): zone 0 (area 1) and half of zone 2: (3 + 4/2) / 8
    assert hit_rate(pred, actual, size, coverage=0.5) == pytest.approx(0.625)


def test_no_crime_gives_nan_and_bad_inputs_raise() -> None:
    assert math.isnan(hit_rate(np.ones(3), np.zeros(3), coverage=0.1))
    with pytest.raises(ValueError, match="coverage"):
        hit_rate(np.ones(3), np.ones(3), coverage=0.0)
    with pytest.raises(ValueError, match="differ"):
        hit_rate(np.ones(3), np.ones(4), coverage=0.5)


def test_daily_scores_pool_crimes_over_days() -> None:
    pred = np.array([[1.0, 0.0], [0.0, 1.0]])
    actual = np.array([[3.0, 1.0], [0.0, 0.0]])  # day 2 has no crime: weighs nothing
    s = daily_ranking_scores(pred, actual, coverages=(0.5,))
    assert s["hit_rate@50%"] == pytest.approx(0.75)
    assert s["pai@50%"] == pytest.approx(1.5)


def test_errors_and_deviance() -> None:
    pred, actual = np.array([1.0, 2.0]), np.array([0.0, 2.0])
    assert mae(pred, actual) == pytest.approx(0.5)
    assert rmse(pred, actual) == pytest.approx(math.sqrt(0.5))
    # 2·[(0 − (0 − 1)) + (2·log(2/2) − 0)] / 2 = 1
    assert poisson_deviance(pred, actual) == pytest.approx(1.0)
    assert poisson_deviance(actual + 1e-12, actual) == pytest.approx(0.0, abs=1e-6)
    assert math.isfinite(poisson_deviance(np.zeros(2), np.ones(2)))


@pytest.mark.slow
@pytest.mark.realdata
def test_train_and_evaluate_cli_on_dc(tmp_path) -> None:
    """`patrol forecast train` then `evaluate --checkpoint`: leaderboard, plots, summary."""
    import json
    import subprocess
    import sys

    import pandas as pd

    from experiments.paths import data_dir

    root = data_dir()
    if root is None or not (root / "dc" / "crime" / "dc_crime_incidents_2024.csv.gz").is_file():
        pytest.skip("DC data not available")
    base = [sys.executable, "-m", "experiments.cli", "forecast"]
    common = ["--city", "dc", "--data-dir", str(root), "--runs-dir", str(tmp_path),
              "--incidents", str(root / "dc" / "crime" / "dc_crime_incidents_2024.csv.gz"),
              "--fit-start", "2024-01-01", "--test-start", "2024-10-01", "--test-end", "2025-01-01"]  # fmt: skip
    res = subprocess.run(
        base + ["train", *common, "--epochs", "1", "--out", str(tmp_path / "ck")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    ck = tmp_path / "ck" / "stgcn.pt"
    assert ck.is_file() and (tmp_path / "ck" / "config.yaml").is_file()
    out = tmp_path / "ev"
    res = subprocess.run(
        base
        + [
            "evaluate",
            *common,
            "--models",
            "long_term",
            "kde",
            "stgcn",
            "--checkpoint",
            str(ck),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    board = pd.read_csv(out / "leaderboard.csv")
    assert set(board["model"]) == {"long_term", "kde", "stgcn"}
    for c in ("mae", "rmse", "poisson_deviance", "hit_rate@1%", "pai@5%", "pai@10%"):
        assert board[c].notna().all()
    assert (board["pai@5%"] > 1.0).all()  # every model beats flagging at random
    shifts = pd.read_csv(out / "by_shift.csv")
    assert set(shifts["shift"]) == {"DAY", "EVENING", "MIDNIGHT"}
    for name in ("leaderboard.md", "coverage_curves.png", "sample_day_maps.png", "run.json"):
        assert (out / name).is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["test_days"] == 92 and summary["best_baseline"] in {"long_term", "kde"}
