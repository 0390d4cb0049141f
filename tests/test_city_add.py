"""`patrol city add` and the whole path a new user walks: OSM extract → risk → train → table.

Through the command line a user types (`python -m experiments.cli …` in a
subprocess): on a tiny grid extract made here (no shared data needed), and on a
real Seattle neighbourhood with the real SPD crime file of the matching year.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from testkit import grid_osm, need

from agents.config import load_config
from agents.train import check_training_env

PATROL = [sys.executable, "-m", "experiments.cli"]


def _patrol(*argv: str, timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run([*PATROL, *argv], capture_output=True, text=True, timeout=timeout)


def _ok(res: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert res.returncode == 0, res.stderr[-3000:]
    return res


@pytest.fixture(scope="module")
def tiny_osm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return grid_osm(tmp_path_factory.mktemp("osm") / "tiny.osm", lon0=-122.330, lat0=47.690)


def test_no_crime_data_is_refused_and_a_fallback_is_explicit(
    tiny_osm: Path, tmp_path: Path
) -> None:
    build = tmp_path / "build"
    add = ["city", "add", "--osm", str(tiny_osm), "--name", "tiny", "--build-dir", str(build)]
    res = _patrol(*add)
    assert res.returncode == 2
    assert "no crime data given" in res.stderr and "--risk synthetic" in res.stderr
    assert not build.exists()  # refused before anything was built
    res = _patrol(*add, "--crime", str(tiny_osm))
    assert res.returncode == 2 and "--crime needs --city-schema" in res.stderr

    out = _ok(_patrol(*add, "--risk", "synthetic", "--traffic-shift", "EVENING")).stdout
    folder = build / "scenarios" / "tiny"
    report = json.loads((folder / "city_report.json").read_text())
    assert (report["junctions"], report["edges"]) == (16, 48)
    assert report["timezone"] == "America/Los_Angeles"
    risk = report["risk"]
    assert risk["mode"] == "synthetic" and risk["incidents_snapped"] > 100
    assert risk["fit"]["start"].startswith("2023-01-01")  # the year before the 2024 window
    assert 0.1 < risk["top10pct_edges_risk_share"] < 1.0 and risk["edges_with_risk"] == 48
    assert report["traffic"]["recorded"]["EVENING"]["vehicle_hours"] > 0
    assert "16 junctions" in out and "next: patrol agents train" in out
    run = json.loads((folder / "risk" / "run.json").read_text())  # provenance, as data risk's
    assert str(tiny_osm) in run["inputs_sha256"]
    # trainable as the configs train: in replay traffic, on the shift recorded
    cfg = load_config("ddqn", overrides=[f"env.scenario={folder}", "env.shift=EVENING"])
    check_training_env(cfg)

    res = _patrol("city", "add", "--osm", str(tiny_osm), "--name", "flat", "--build-dir",
                  str(build), "--risk", "uniform", "--traffic-shift", "DAY")  # fmt: skip
    flat = json.loads((build / "scenarios/flat/city_report.json").read_text())
    assert _ok(res) and flat["risk"]["mode"] == "uniform"
    assert flat["risk"]["top10pct_edges_risk_share"] == pytest.approx(5 / 48, abs=1e-3)


def _train_evaluate_table(scenario: Path, runs: Path, *, episodes: int) -> list[dict[str, str]]:
    """One shift of DDQN, evaluated beside two heuristics on one episode set, and the table."""
    run = runs / "ddqn-seed0"
    _ok(_patrol("agents", "train", "--algo", "ddqn", "--scenario", str(scenario), "--shifts", "1",
                "--run-dir", str(run), "--set", "logger.progress=false"))  # fmt: skip
    assert (run / "policy.pt").is_file()
    _ok(_patrol("agents", "evaluate", "--policy", str(run), "idleness", "risk-tour",
                "--scenario", str(scenario), "--episodes", str(episodes), "--holdout-days", "2",
                "--traffic", "replay", "--workers", "2", "--out", str(runs / "eval")))  # fmt: skip
    _ok(_patrol("agents", "table", "--eval", str(runs / "eval"), "--train", str(run),
                "--out", str(runs / "table"), "--compare", "ddqn:risk-tour"))  # fmt: skip
    with (runs / "table" / "table.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert (runs / "table" / "learning_curves.png").is_file()
    assert "ddqn − risk-tour" in (runs / "table" / "paired.md").read_text()
    return rows


@pytest.mark.slow
def test_tiny_extract_from_osm_to_the_result_table(tiny_osm: Path, tmp_path: Path) -> None:
    build = tmp_path / "build"
    _ok(_patrol("city", "add", "--osm", str(tiny_osm), "--name", "tiny", "--build-dir",
                str(build), "--risk", "synthetic", "--traffic-shift", "EVENING"))  # fmt: skip
    rows = _train_evaluate_table(build / "scenarios" / "tiny", tmp_path / "runs", episodes=2)
    by = {r["policy"]: r for r in rows}
    assert set(by) == {"ddqn", "idleness", "risk-tour"}
    assert by["ddqn"]["seeds"] == "1" and by["ddqn"]["ci_over"] == "episodes"
    assert float(by["risk-tour"]["reward"]) > 0


NORTHGATE = "seattle/network/osm/seattle_osm_northgate_dual_carriageway.osm"
SPD_2020 = "seattle/crime/seattle_spd_crime_data_2020.csv.gz"


@pytest.mark.slow
@pytest.mark.realdata
@pytest.mark.timeout(3600)
def test_northgate_with_real_crime_from_osm_to_the_result_table(data: Path, tmp_path: Path) -> None:
    """North Seattle (not downtown) with SPD 2020 incidents fitting the 2021 risk."""
    osm, crime = need(data, NORTHGATE), need(data, SPD_2020)
    build = tmp_path / "build"
    _ok(_patrol("city", "add", "--osm", str(osm), "--name", "northgate", "--city", "seattle",
                "--crime", str(crime), "--city-schema", "seattle", "--data-dir", str(data),
                "--build-dir", str(build), "--traffic-shift", "EVENING"))  # fmt: skip
    folder = build / "scenarios" / "northgate"
    report = json.loads((folder / "city_report.json").read_text())
    assert report["timezone"] == "America/Los_Angeles"
    assert report["date_window"] == {"start": "2021-01-01", "end": "2021-12-31"}
    assert report["risk"]["fit"]["start"].startswith("2020-01-01")  # the year before 2021
    assert report["risk"]["fit"]["incidents"] > 10_000  # the whole city's 2020 incidents
    assert report["risk"]["incidents_snapped"] > 100  # those on Northgate's roads
    rows = _train_evaluate_table(folder, tmp_path / "runs", episodes=2)
    assert {r["policy"] for r in rows} == {"ddqn", "idleness", "risk-tour"}


@pytest.mark.realdata
def test_crime_data_that_misses_the_area_is_refused_naming_the_fallbacks(
    data: Path, tmp_path: Path
) -> None:
    """Seattle's incidents for a grid in Spokane: none on its roads, so no risk from them."""
    crime = need(data, SPD_2020)
    osm = grid_osm(tmp_path / "spokane.osm", lon0=-117.420, lat0=47.660)
    res = _patrol("city", "add", "--osm", str(osm), "--name", "spokane", "--crime", str(crime),
                  "--city-schema", "seattle", "--dates", "2021-01-01:2021-01-31",
                  "--data-dir", str(data), "--build-dir", str(tmp_path / "build"))  # fmt: skip
    assert res.returncode == 2, res.stderr[-2000:]
    assert "0 of all within 60 m of the roads" in res.stderr
    assert "--risk synthetic or --risk uniform" in res.stderr and "Traceback" not in res.stderr
    risk = tmp_path / "build/scenarios/spokane/risk"
    assert not list(risk.glob("*_risk.parquet"))  # no tables of no incident left behind
