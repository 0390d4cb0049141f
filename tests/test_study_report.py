"""The study's figures, maps and report from an experiment folder, and both pages in Chromium."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from browser_kit import check_page, find_or_install_chromium
from study_kit import study_folder
from testkit import crossroads_scenario

from agents.baselines import make_policy
from experiments import study_files as sf
from experiments.demo import mean_rows, write_demo_page
from experiments.episode_record import record_zone_hours
from experiments.figures import plot_patrol_map
from experiments.patrol_runs import run_policies
from experiments.study_figures import (
    curve_band,
    figures_for,
    learning_curves,
    lorenz_gini,
    lorenz_points,
    policy_bars,
    transfer_means,
)
from experiments.study_report import build_report
from patrol_sim.env import PatrolEnv

# the crossroads' roads with risk, so the recorded shifts have incidents to intercept
RISK = {"n0_0-n0_1": 0.8, "n1_1-n1_2": 0.5, "n1_0-n1_1": 0.3, "n2_1-n1_1": 0.6}
DATES = ["2024-10-01", "2024-10-02", "2024-10-03"]


@pytest.fixture(scope="module")
def chromium() -> str:
    return find_or_install_chromium()


@pytest.fixture(scope="module")
def shifts(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Real crossroads shifts: a study folder with one recorded, and a demo page's folder."""
    root = tmp_path_factory.mktemp("shifts")
    env = PatrolEnv(crossroads_scenario(root / "scen", risk=RISK), background_traffic=False,
                    incidents="sample")  # fmt: skip
    try:
        study = study_folder(root / "runs", env)
        demo = root / "demo"
        rows = run_policies(
            env, [make_policy(p, seed=0) for p in ("random", "fixed-loop")], seeds=[0, 1, 2],
            episode_options=[{"date": d} for d in DATES],
            on_episode=lambda p, k, e: k == 0 and plot_patrol_map(
                e, demo / f"path_{p}.png", title=f"{p} patrol"),
        )  # fmt: skip
    finally:
        env.close()
    return {"runs": root / "runs", "study": study, "demo": demo, "rows": rows}


@pytest.fixture(scope="module")
def report(shifts: dict) -> tuple[Path, Path]:
    from experiments.bench._common import BenchResult

    bench = BenchResult("cities")  # what the cities bench measured of crossroads' replay
    for key, value in {"edges": 805, "edge_tt_rel_err_median": 0.071, "edge_tt_rel_err_p90": 0.38,
                       "path_tt_rel_err_median": 0.019}.items():  # fmt: skip
        bench.add(f"fidelity.crossroads.replay.{key}", value, "ratio")
    bench.add("ranking_identical.crossroads", 1.0, "bool", target=">= 1")
    bench.write(shifts["runs"])
    return build_report(shifts["runs"])


def test_lorenz_curve_and_gini_by_hand() -> None:
    # crime 0.5/0.3/0.2, patrol 0.1/0.3/0.6: ratios 0.2, 1, 3 → already in order
    pts = lorenz_points(np.array([0.5, 0.3, 0.2]), np.array([0.1, 0.3, 0.6]))
    assert pts == pytest.approx(np.array([[0, 0], [0.5, 0.1], [0.8, 0.4], [1.0, 1.0]]))
    # area = 0.5·0.05 + 0.3·0.25 + 0.2·0.7 = 0.24 → Gini 1 − 0.48
    assert lorenz_gini(pts) == pytest.approx(0.52)
    same = lorenz_points(np.array([0.2, 0.8]), np.array([0.2, 0.8]))
    assert lorenz_gini(same) == pytest.approx(0.0, abs=1e-12)


def test_figures_follow_what_the_csvs_vary(tmp_path: Path) -> None:
    folder = study_folder(tmp_path)
    drawn = {f.path for f in figures_for(folder)}
    assert drawn == {
        f"figures/{n}.png"
        for n in (
            "learning_curves",
            "reward",
            "noise",
            "transfer",
            "forecast_intercepted",
            "forecast_risk_covered",
            "lorenz",
            "zone_hours",
        )
    }  # fmt: skip  (no map: nothing recorded a shift)
    for f in drawn:
        assert (folder / f).stat().st_size > 20_000
    # one noise level, one forecaster, no transfer: only what still varies is drawn
    ep = pd.read_csv(folder / sf.EPISODES_FILE)
    keep = (ep["noise"] == 0) & (ep["forecaster"] == "stgcn") & (ep["trained_on"] == ep["scenario"])
    ep[keep].to_csv(folder / sf.EPISODES_FILE, index=False)
    drawn = {Path(f.path).stem for f in figures_for(folder)}
    assert drawn == {"learning_curves", "reward", "lorenz", "zone_hours"}  # several policies


def test_transfer_bars_keep_each_training_city_apart() -> None:
    """Three cities: the bars on one city are its native runs and one per city trained on."""
    rows = [{"trained_on": src, "scenario": dst, "algo": "ddqn", "run_seed": seed,
             "episode": k, "reward": base + seed + k}
            for src, dst, base in (("a", "a", 100.0), ("b", "a", 50.0), ("c", "a", 10.0),
                                   ("a", "b", 70.0), ("b", "b", 90.0))
            for seed in (0, 1) for k in (0, 1)]  # fmt: skip
    stats = transfer_means(pd.DataFrame(rows))
    assert stats is not None
    got = {(r.evaluated, r.trained): r.mean for r in stats.itertuples()}
    assert got == {("ddqn on a", "native"): 101.0, ("ddqn on a", "from b"): 51.0,
                   ("ddqn on a", "from c"): 11.0, ("ddqn on b", "native"): 91.0,
                   ("ddqn on b", "from a"): 71.0}  # fmt: skip
    native_only = pd.DataFrame([r for r in rows if r["trained_on"] == r["scenario"]])
    assert transfer_means(native_only) is None


def test_zone_hours_are_the_risk_tables_mean_per_hour_of_day(tmp_path: Path) -> None:
    from patrol_io.risk_tables import write_risk_table

    hours = pd.date_range("2024-10-01", periods=48, freq="h", tz="America/New_York")
    zr = pd.DataFrame({"zone_id": ["a"] * 48 + ["b"] * 48, "hour_start": list(hours) * 2,
                       "risk": [float(i) for i in range(48)] + [1.0] * 48})  # fmt: skip
    write_risk_table("zone_risk", zr, tmp_path / "zone_risk.parquet")
    record_zone_hours(tmp_path / "zone_risk.parquet", tmp_path, scenario="x")
    got = pd.read_csv(tmp_path / sf.ZONE_HOURS_FILE)
    assert list(got.columns) == sf.ZONE_HOUR_COLUMNS and len(got) == 48
    a = got[got["zone_id"] == "a"].set_index("hour")["risk"]
    assert a[0] == 12.0 and a[23] == 35.0  # (h + (h + 24)) / 2, by local hour
    assert (got.loc[got["zone_id"] == "b", "risk"] == 1.0).all()


def test_learning_curve_band_is_the_ci_over_seeds() -> None:
    """Seeds at rewards 1/2/3 on every shift: the band is 2 ± t(0.975, 2)·1/√3."""
    curves = pd.DataFrame([{"scenario": "x", "policy": "ddqn", "algo": "ddqn", "seed": s,
                            "shift": k, "reward": s + 1.0} for s in range(3) for k in range(6)])  # fmt: skip
    x, mean, half = curve_band(curves, window=3)
    assert list(x) == list(range(6)) and mean == pytest.approx(np.full(6, 2.0))
    assert half == pytest.approx(np.full(6, 4.302653 / np.sqrt(3)), rel=1e-5)
    # the moving mean: a step on seed 0 at shift 3 is spread over the next 3 shifts
    curves.loc[(curves["seed"] == 0) & (curves["shift"] >= 3), "reward"] = 4.0
    _, mean, _ = curve_band(curves, window=3)
    assert mean[2:] == pytest.approx([2.0, 2.0 + 1 / 3, 2.0 + 2 / 3, 3.0])


def test_report_gathers_figures_claims_and_provenance(report: tuple[Path, Path]) -> None:
    index, md = report
    page = index.read_text()
    for f in ["study/figures/learning_curves.png", "study/figures/patrol_map_crossroads.png",
              "study/maps/map_crossroads.html", "study/table.md"]:  # fmt: skip
        assert (index.parent / f).is_file(), f
        assert f in page or f.endswith(".md")
    assert "t(9) = 18.27" in page and "disagrees" in page
    assert "patrol experiments run study --budget quick" in page
    assert "http://" not in page and "https://" not in page
    text = md.read_text()
    assert "| study | PPO earns more reward than DDQN | t(9) = 18.27, p < 1e-4 |" in text
    assert "](study/figures/lorenz.png)" in text
    # each faster traffic mode an experiment used, with what the cities bench measured of it
    assert "| crossroads | replay | study | 805 | 7.1% | 38.0% | 1.9% | yes |" in text
    assert ("| crossroads-b | none | study | not measured | not measured | not measured | "
            "not measured | not measured |") in text  # fmt: skip
    assert "What the faster traffic modes give up against micro" in page
    the_map = (index.parent / "study/maps/map_crossroads.html").read_text()
    assert re.search(r"<script[^>]*\ssrc=", the_map) is None and "Plotly" in the_map  # inlined


def test_report_opens_in_chromium(report: tuple[Path, Path], chromium: str) -> None:
    seen = check_page(chromium, report[0])
    assert seen.errors == []
    assert len(seen.images) == 9 and all(seen.images.values()), seen.images
    # every trace drawn: ≥ 1 band of roads by risk, the path, missed and intercepted incidents
    ((data, drawn),) = seen.maps.values()
    assert list(seen.maps) == ["map_crossroads.html"] and data == drawn >= 4, seen.maps
    assert seen.too_wide == [] and seen.scroll_width <= seen.page_width


def test_demo_page_opens_in_chromium(shifts: dict, chromium: str, tmp_path: Path) -> None:
    demo, rows = shifts["demo"], shifts["rows"]
    policy_bars(rows, demo / "policies.png", keys=["reward", "risk_covered", "intercepted"])
    curve = learning_curves(pd.DataFrame([
        {"scenario": "crossroads", "policy": "ddqn", "algo": "ddqn", "seed": 0, "shift": k,
         "reward": float(k)} for k in range(10)]), demo / "ddqn" / "learning_curve.png")  # fmt: skip
    page = write_demo_page(demo, rows, scenario="crossroads", shift="EVENING", dates=DATES,
                           curve=curve)  # fmt: skip
    html = page.read_text()
    assert "risk covered per shift" in html and "risk_covered" not in html  # words, not keys
    means = {r["policy"]: r for r in mean_rows(rows, ["reward"], pm=False)}
    random = [r["reward"] for r in rows if r["policy"] == "random"]
    assert len(random) == 3 and means["random"]["reward"] == pytest.approx(np.mean(random))
    assert " ±\u00a0" in html  # mean ± CI, kept on one line after the ±
    seen = check_page(chromium, page)
    assert seen.errors == []
    assert len(seen.images) == 4 and all(seen.images.values()), seen.images
    assert seen.too_wide == [] and seen.scroll_width <= seen.page_width
    json.dumps(rows, default=float)  # the rows are what metrics.json holds


def test_a_maps_incident_counts_say_how_many_lie_beyond_it() -> None:
    """The replay reads the whole city's incidents: the legend counts those off the map."""
    from experiments.study_figures import _count_label

    missed = pd.Series([True, True, True, False])
    on_map = pd.Series([True, False, False, True])
    assert (
        _count_label("incident missed", missed, on_map) == "incident missed (3, 2 beyond the map)"
    )
    assert _count_label("incident intercepted", ~missed, on_map) == "incident intercepted (1)"
