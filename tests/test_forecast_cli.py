"""`patrol forecast train | evaluate` on real DC data over a short window (fast)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from testkit import need

DC_2024 = Path("dc/crime/dc_crime_incidents_2024.csv.gz")
# 91 training days (the evaluation needs 60, the ST-GCN 28 of warm-up and 30 of validation)
SPLIT = ["--fit-start", "2024-01-01", "--test-start", "2024-04-01", "--test-end", "2024-04-08"]


def _patrol(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "experiments.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


@pytest.mark.realdata
def test_forecast_cli_takes_incidents_and_dates(tmp_path: Path, data: Path) -> None:
    """Raw files or the ingested parquet give the same leaderboard over the months asked for."""
    root = data
    need(data, str(DC_2024))
    parquet = tmp_path / "dc" / "incidents.parquet"
    res = _patrol("data", "ingest", "--city", "dc", "--input", str(root / DC_2024),
                  "--out", str(parquet), "--data-dir", str(root))  # fmt: skip
    assert res.returncode == 0, res.stderr
    common = ["--city", "dc", "--data-dir", str(root), "--runs-dir", str(tmp_path), *SPLIT]

    res = _patrol("forecast", "train", *common, "--incidents", str(parquet), "--epochs", "1",
                  "--samples-per-epoch", "8", "--out", str(tmp_path / "ck"))  # fmt: skip
    assert res.returncode == 0, res.stderr
    ck = tmp_path / "ck" / "stgcn.pt"
    run = json.loads((tmp_path / "ck" / "run.json").read_text())
    assert ck.is_file() and str(parquet) in json.dumps(run)  # the input is recorded

    boards = {}
    for name, incidents in (("raw", root / DC_2024), ("parquet", parquet)):
        out = tmp_path / f"ev-{name}"
        res = _patrol("forecast", "evaluate", *common, "--incidents", str(incidents),
                      "--models", "long_term", "hour_of_week", "stgcn", "--checkpoint", str(ck),
                      "--out", str(out))  # fmt: skip
        assert res.returncode == 0, res.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["test_days"] == 7
        assert summary["test_start"].startswith("2024-04-01")
        assert summary["test_end"].startswith("2024-04-07 23:00")
        boards[name] = pd.read_csv(out / "leaderboard.csv").drop(
            columns=["fit_s", "predict_s_per_day"]
        )
    assert set(boards["raw"]["model"]) == {"long_term", "hour_of_week", "stgcn"}
    pd.testing.assert_frame_equal(boards["raw"], boards["parquet"])


@pytest.mark.realdata
def test_forecast_cli_refuses_a_split_without_enough_history(tmp_path: Path, data: Path) -> None:
    root = data
    need(data, str(DC_2024))
    res = _patrol("forecast", "evaluate", "--city", "dc", "--data-dir", str(root),
                  "--runs-dir", str(tmp_path), "--incidents", str(root / DC_2024),
                  "--fit-start", "2024-01-01", "--test-start", "2024-02-01",
                  "--test-end", "2024-02-08", "--models", "long_term")  # fmt: skip
    assert res.returncode == 2
    assert "training days before 2024-02-01: need at least 60" in res.stderr
