"""Exploratory figures and the table of the study's claims beside the data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments.cli import main as patrol
from forecasting.incidents.explore import claims_table, explore, peak_window
from forecasting.pipeline import synthetic_incidents_for_scenario

TZ = "America/New_York"
FIGURES = [
    "by_hour.png",
    "by_weekday.png",
    "by_offense.png",
    "zone_hour_heatmap.png",
    "kde_map.png",
]
TABLES = [
    "by_hour.csv",
    "by_weekday.csv",
    "by_offense.csv",
    "zone_hour.csv",
    "claims.csv",
    "claims.md",
]


def _frame(times: pd.DatetimeIndex, groups: list[str], offenses: list[str]) -> pd.DataFrame:
    n = len(times)
    return pd.DataFrame(
        {
            "time": times.tz_convert("UTC"),
            "timezone": TZ,
            "offense_group": groups,
            "offense": offenses,
            "lat": np.full(n, 40.0),
            "lon": np.full(n, -76.0),
        }
    )


def test_claims_are_computed_not_assumed() -> None:
    # 10 Tuesdays at 18:00 local, 7 thefts of 10
    t = pd.date_range("2024-01-02 18:00", periods=10, freq="7D", tz=TZ)
    groups = ["theft"] * 7 + ["robbery"] * 3
    offenses = ["THEFT/OTHER"] * 5 + ["THEFT F/AUTO"] * 2 + ["ROBBERY"] * 3
    c = claims_table(_frame(t, groups, offenses)).set_index("claim")
    assert c.loc["peak hours (occurred)", "verdict"] == "supported"
    assert c.loc["peak hours (occurred)", "value"] == 1.0
    assert c.loc["busiest weekday (occurred)", "value"] == "Tuesday"
    assert c.loc["theft share", "value"] == pytest.approx(0.7)
    assert c.loc["theft share", "verdict"] == "supported"
    assert c.loc["top three offenses", "value"] == "THEFT/OTHER; ROBBERY; THEFT F/AUTO"
    # the same number of incidents on Monday mornings, mostly robbery: every claim fails
    t2 = pd.date_range("2024-01-01 09:00", periods=10, freq="7D", tz=TZ)
    c2 = claims_table(_frame(t2, ["robbery"] * 10, ["ROBBERY"] * 10)).set_index("claim")
    assert (c2.loc[["peak hours (occurred)", "busiest weekday (occurred)", "theft share"],
                   "verdict"] == "not supported").all()  # fmt: skip


def test_peak_window_wraps_midnight() -> None:
    by_hour = np.zeros(24)
    by_hour[[22, 23, 0, 1, 2]] = 1
    assert peak_window(by_hour, 5) == (22, 1.0)


def test_explore_writes_figures_and_tables(synthetic_build: Path, tmp_path: Path) -> None:
    paths = synthetic_incidents_for_scenario(
        synthetic_build, start="2024-09-01", end="2024-10-31", seed=0,
        out_csv=tmp_path / "s.csv", incidents_parquet=tmp_path / "inc.parquet",
    )  # fmt: skip
    out = explore("synthetic", incidents_parquet=paths["incidents"], out_dir=tmp_path / "x",
                  data_dir=None)  # fmt: skip
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    for name in TABLES:
        assert (out / name).stat().st_size > 0, name
    inc = pd.read_parquet(paths["incidents"])
    assert pd.read_csv(out / "by_hour.csv")["incidents"].sum() == len(inc)
    assert pd.read_csv(out / "zone_hour.csv", index_col=0).to_numpy().sum() == len(inc)
    assert "| peak hours (occurred) |" in (out / "claims.md").read_text()


@pytest.mark.realdata
def test_dc_claims_from_the_real_file(data: Path, tmp_path: Path) -> None:
    """`patrol data explore --city dc` ingests DC 2024 itself; its numbers match the raw file."""
    rc = patrol(["data", "explore", "--city", "dc", "--data-dir", str(data), "--out",
                 str(tmp_path)])  # fmt: skip
    assert rc == 0
    claims = pd.read_csv(tmp_path / "claims.csv").set_index("claim")
    raw = pd.read_csv(data / "dc/crime/dc_crime_incidents_2024.csv.gz", dtype=str)
    theft = raw["OFFENSE"].isin(["THEFT/OTHER", "THEFT F/AUTO"]).mean()
    assert float(claims.loc["theft share", "value"]) == pytest.approx(theft, abs=2e-3)
    top3 = "; ".join(raw["OFFENSE"].value_counts().index[:3])
    assert claims.loc["top three offenses", "value"] == top3
    rep = pd.to_datetime(raw["REPORT_DAT"], format="%Y/%m/%d %H:%M:%S+00", utc=True)
    day = rep.dt.tz_convert(TZ).dt.day_name().value_counts().idxmax()
    assert claims.loc["busiest weekday (reported)", "value"] == day
    heat = pd.read_csv(tmp_path / "zone_hour.csv", index_col=0)
    assert len(heat) >= 40  # DC's 46 neighbourhood clusters
