"""forecast-to-patrol: each source's risk tables, scoring under the oracle's risk, end to end.

The crossroads (a 3 × 3 grid of 200 m blocks) with a hand-made incident log: the
history puts every incident at the west side, the one held-out shift (2024-10-03,
EVENING) puts its three at the east side, so a source that read the held-out
incidents would show it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from study_kit import fake_city_dirs
from testkit import TZ, _lonlat, crossroads_scenario

from experiments.study_forecasts import CityData, ForecastSettings, make_sources
from patrol_io.risk_tables import edge_risk_table, read_risk_table, table_path, write_risk_table
from patrol_sim.env import PatrolEnv

WEST, EAST = "n0_0-n0_1", "n2_1-n2_2"  # the two roads the incidents lie on
HELD_OUT = ["2024-10-03"]
SOURCES = ("uniform", "hour_of_week", "long_term", "oracle")


def _incidents(held_out_at: tuple[float, float] = (2.0, 1.5)) -> pd.DataFrame:
    """Two a day on WEST from August to October 2nd; three on the held-out evening, one in
    its early morning."""
    rows = []
    for day in pd.date_range("2024-08-01", "2024-10-02", freq="D"):
        for hour in (10, 17):
            rows.append((day + pd.Timedelta(hours=hour, minutes=30), (0.0, 0.5), 1.0))
    for hm in ((16, 10), (17, 20), (18, 40)):
        rows.append((pd.Timestamp("2024-10-03") + pd.Timedelta(hours=hm[0], minutes=hm[1]),
                     held_out_at, 2.0))  # fmt: skip
    # the night before's MIDNIGHT shift, of which the window holds the 7 hours after 0:00
    rows.append((pd.Timestamp("2024-10-03 02:00"), (1.5, 2.0), 7.0))
    lonlat = [_lonlat(*ij) for _, ij, _ in rows]
    times = pd.DatetimeIndex([t for t, _, _ in rows]).tz_localize(TZ).tz_convert("UTC")
    return pd.DataFrame({
        "incident_id": [f"t:{k}" for k in range(len(rows))], "time": times,
        "lon": [p[0] for p in lonlat], "lat": [p[1] for p in lonlat],
        "severity": [s for _, _, s in rows], "offense_group": "theft", "is_violent": False,
        "is_property": True, "weapon_involved": False,
    })  # fmt: skip


def _sources(root: Path, incidents: pd.DataFrame) -> dict[str, Path]:
    sdir = crossroads_scenario(root / "crossroads")
    incidents.to_parquet(root / "incidents.parquet")
    settings = ForecastSettings(
        SOURCES, ("risk-tour",), {"crossroads": CityData("2024-08-01", str(root / "incidents.parquet"))},
    )  # fmt: skip
    return make_sources(sdir, settings, held_out=HELD_OUT, folder=root / "sources",
                        say=lambda _: None)  # fmt: skip


def _edge_risk(folder: Path) -> pd.DataFrame:
    """[hour × edge] of a source's edge_risk."""
    er = read_risk_table("edge_risk", table_path(folder, "edge_risk"))
    return er.pivot(index="hour_start", columns="edge_id", values="risk")


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return _sources(tmp_path_factory.mktemp("sources"), _incidents())


def test_each_source_is_a_risk_table_set_of_the_contract(sources: dict[str, Path]) -> None:
    evening = pd.date_range("2024-10-03 15:00", periods=8, freq="h", tz=TZ)
    for name, folder in sources.items():
        zr = read_risk_table("zone_risk", table_path(folder, "zone_risk"))
        ez = read_risk_table("edge_zone", table_path(folder, "edge_zone"))  # shares sum to 1
        er = _edge_risk(folder)
        assert str(zr["hour_start"].dt.tz) == TZ, name
        # the window rule: the held-out date's hours and the 8-hour morning tail
        assert len(er) == 24 + 8 and set(evening) <= set(er.index), name
        again = edge_risk_table(zr, ez).pivot(index="hour_start", columns="edge_id", values="risk")
        np.testing.assert_allclose(
            er.to_numpy(), again.loc[er.index, er.columns].to_numpy(), atol=1e-12, err_msg=name
        )  # edge risk = Σ zone risk · share


def test_uniform_is_uniform_and_the_oracle_is_the_held_out_shift(sources: dict[str, Path]) -> None:
    import sumolib

    net = sumolib.net.readNet(
        str(next((sources["uniform"].parents[1]).glob("crossroads/*.net.xml")))
    )
    length = pd.Series({e.getID(): e.getLength() for e in net.getEdges()})
    uni = _edge_risk(sources["uniform"])
    per_m = uni / length[uni.columns]
    assert per_m.to_numpy().std() < 1e-9 * per_m.to_numpy().mean()  # every metre, every hour
    # its total is the hour-of-week average's mean total per hour
    assert uni.sum(axis=1).iloc[0] == pytest.approx(
        _edge_risk(sources["hour_of_week"]).sum(axis=1).mean()
    )

    oracle = _edge_risk(sources["oracle"])
    evening = oracle.index[(oracle.index.hour >= 15) & (oracle.index.hour < 23)]
    # the shift's 3 incidents × severity 2, over its 8 hours, all of it on its roads
    assert oracle.loc[evening].sum(axis=1).to_numpy() == pytest.approx(np.full(8, 6.0 / 8))
    night = oracle.index[oracle.index < pd.Timestamp("2024-10-03 07:00", tz=TZ)]
    assert oracle.loc[night].sum(axis=1).to_numpy() == pytest.approx(np.full(7, 1.0))  # 7 ÷ 7 h
    assert oracle.drop(evening).drop(night).to_numpy().sum() == 0.0  # the rest had none
    east_share = oracle.loc[evening, [EAST, EAST.split("-")[1] + "-" + EAST.split("-")[0]]].sum(
        axis=1
    )
    assert (east_share > 0.9 * 6.0 / 8).all()
    assert oracle.loc[evening, WEST].max() < 1e-3  # where the history is, the oracle is not
    for name in ("hour_of_week", "long_term"):  # the forecasts learned the history: west
        fc = _edge_risk(sources[name]).loc[evening]
        assert fc[WEST].sum() > 20 * fc[EAST].sum(), name


def test_only_the_oracle_reads_the_held_out_shift(sources: dict[str, Path], tmp_path: Path) -> None:
    """Leakage in reverse: move the held-out shift's incidents; only the oracle's risk of
    that day moves (a rolling forecast of the next morning may read them: they are past)."""
    moved = _sources(tmp_path, _incidents(held_out_at=(1.0, 2.0)))
    day = pd.Timestamp("2024-10-04", tz=TZ)
    for name in SOURCES:
        a, b = _edge_risk(sources[name]), _edge_risk(moved[name])
        a, b = a[a.index < day], b[b.index < day]
        if name == "oracle":
            assert not np.allclose(a.to_numpy(), b.to_numpy())
        else:
            pd.testing.assert_frame_equal(a, b, obj=name)


def _risk_folder(folder: Path, base: Path, scale: dict[str, float] | float) -> Path:
    """A risk folder whose edge_risk is ``base``'s scaled (per edge, or all by one factor)."""
    er = pd.read_parquet(base)
    factor = er["edge_id"].map(scale).fillna(0.0) if isinstance(scale, dict) else scale
    folder.mkdir(parents=True)
    er.assign(risk=er["risk"] * factor).to_parquet(table_path(folder, "edge_risk"))
    return folder


def _drive(env: PatrolEnv, decisions: int = 120, *, dwell_every: int = 0) -> dict:
    """The risk tour's first ``decisions`` of the 2024-10-02 evening shift (a dwell instead
    at every ``dwell_every``-th): the env's stats."""
    from agents.baselines import make_policy

    policy = make_policy("risk-tour")
    obs, _ = env.reset(seed=0, options={"date": "2024-10-02"})
    policy.reset(env)
    for k in range(decisions):
        dwell = dwell_every and k % dwell_every == dwell_every - 1
        obs, *_ = env.step(2 * env.K if dwell else policy.act(obs, env))  # the dwell slot
    return dict(env.stats)


def test_scoring_under_another_risk_by_hand(tmp_path: Path) -> None:
    """The policy is steered by one table and scored under another: the scored risk is
    the hand-computed sum over the visits of the scored edge, the path is the same."""
    risk = {"n0_0-n0_1": 0.8, "n1_1-n1_2": 0.5, "n1_0-n1_1": 0.3, "n2_1-n1_1": 0.6}
    sdir = crossroads_scenario(tmp_path / "scen", risk=risk)
    base = sdir / "risk" / "edge_risk.parquet"
    double = _risk_folder(tmp_path / "double", base, 2.0)
    one = _risk_folder(tmp_path / "one", base, {"n1_1-n1_2": 1.0})  # 0.5 per hour on one road
    runs = {}
    for name, scored, dwell_every in (("double", double, 0), ("one", one, 0),
                                      ("double, dwelling", double, 4)):  # fmt: skip
        env = PatrolEnv(
            sdir, background_traffic=False, incidents="none", score_risk_dir=str(scored)
        )
        try:
            runs[name] = (_drive(env, dwell_every=dwell_every), list(env.visits), env.t0)
        finally:
            env.close()
    for name in ("double", "double, dwelling"):  # linear in the risk, driving and watching
        m = runs[name][0]
        assert m["scored_risk_covered"] == pytest.approx(2 * m["risk_covered"]), name
    assert runs["double, dwelling"][0]["dwells"] > 10
    m, visits, t0 = runs["double"]
    m1, visits1, _ = runs["one"]
    assert len(visits) > 100 and visits1 == visits  # the scoring risk steers nothing
    assert m1["risk_covered"] == m["risk_covered"] and m1["dwells"] == 0
    j = env.road.index["n1_1-n1_2"]
    times = [t for t, e in visits if e == j]
    idle = np.diff([t0, *times])  # seconds unwatched before each entry, from the shift's start
    assert times and m1["scored_risk_covered"] == pytest.approx(
        0.5 * np.minimum(idle, 7200).sum() / 3600
    )


def test_a_risk_folder_steers_the_policy(tmp_path: Path) -> None:
    """risk_dir replaces the scenario's risk: its risk is what risk_covered measures."""
    sdir = crossroads_scenario(tmp_path / "scen", risk={"n0_0-n0_1": 0.8, "n2_1-n2_2": 0.1})
    flipped = _risk_folder(tmp_path / "flip", sdir / "risk" / "edge_risk.parquet",
                           {"n0_0-n0_1": 0.1 / 0.8, "n2_1-n2_2": 8.0})  # fmt: skip
    got = {}
    for name, folder in (("own", None), ("flipped", flipped)):
        env = PatrolEnv(sdir, background_traffic=False, incidents="none",
                        risk_dir=None if folder is None else str(folder))  # fmt: skip
        try:
            got[name] = (_drive(env), list(env.visits))
        finally:
            env.close()
    assert got["own"][1] != got["flipped"][1]  # another risk, another patrol
    for m, _ in got.values():
        assert m["scored_risk_covered"] == m["risk_covered"]  # no scoring risk: the same


@pytest.mark.slow
def test_the_quick_experiment_end_to_end(tmp_path: Path) -> None:
    """A 1-shift DDQN and the risk tour steered by three sources on two saved shifts:
    the table, forecast.csv and the bars are written from real runs."""
    import yaml

    from experiments.study import run_experiment

    build = tmp_path / "build"
    sdir = crossroads_scenario(build / "scenarios" / "crossroads", end=pd.Timestamp("2024-10-04").date(),
                               risk={"n0_0-n0_1": 0.8, "n2_1-n2_2": 0.3})  # fmt: skip
    hours = pd.date_range("2024-10-01", "2024-10-05 08:00", freq="h", tz=TZ, inclusive="left")
    write_risk_table("zone_risk", pd.DataFrame({"zone_id": "all", "hour_start": hours, "risk": 1.1}),
                     sdir / "risk" / "zone_risk.parquet")  # the zone × hour heatmap's  # fmt: skip
    incidents = _incidents()
    incidents.to_parquet(tmp_path / "incidents.parquet")
    config = {
        "title": "forecast to patrol, tiny", "analysis": "forecast-to-patrol", "algos": ["ddqn"],
        "heuristics": ["risk-tour"], "holdout_days": 2,
        "forecast": {"sources": ["uniform", "hour_of_week", "oracle"], "steer": ["risk-tour"],
                     "cities": {"crossroads": {"history_start": "2024-08-01"}}},
        "budgets": {"quick": {"seeds": 1, "shifts": 1, "episodes": 2,
                              "cities": {"crossroads": {"train": "none", "eval": "none",
                                                        "incidents": str(tmp_path / "incidents.parquet")}}}},
    }  # fmt: skip
    path = tmp_path / "tiny-forecast.yaml"
    path.write_text(yaml.safe_dump(config))
    lines, folder = run_experiment(str(path), "quick", runs_dir=tmp_path / "runs",
                                   build_dir=str(build), say=lambda _: None)  # fmt: skip
    assert folder is not None, lines
    table = pd.read_csv(folder / "forecast.csv")
    assert set(table["forecaster"]) == {"uniform", "hour_of_week", "oracle"}
    assert set(table["policy"]) == {"risk-tour", "ddqn"}
    assert (table["shifts"] == 2).all()
    oracle = table[table["forecaster"] == "oracle"]
    assert (oracle["scored_risk_covered_share"] == 1.0).all()
    md = (folder / "table.md").read_text()
    assert "share of the oracle's margin" in md and "risk from hour_of_week" in md
    for name in ("forecast_intercepted.png", "forecast_risk_covered.png"):
        assert (folder / "figures" / name).stat().st_size > 20_000
    ep = pd.read_csv(folder / "episodes.csv")
    steered = ep[ep["forecaster"] != "scenario"]
    assert (steered["incidents"] == steered.groupby("date")["incidents"].transform("first")).all()
    shutil.rmtree(tmp_path / "runs" / "experiments" / "_sweeps")  # big: checkpoints


def test_the_config_is_checked_and_shares_the_sweeps(tmp_path: Path) -> None:
    """Its sweeps are dqn-vs-ddqn's (nothing trained twice); a config without the margin's
    two ends, or without a city's history, is refused by name."""
    from experiments import study_config

    cfg = study_config.load("forecast-to-patrol")
    dirs = fake_city_dirs(cfg, "paper", tmp_path)  # with the incidents the shifts replay
    ours = study_config.expand(cfg, "paper", runs_dir=tmp_path, scenario_dirs=dirs)
    theirs = study_config.expand(study_config.load("dqn-vs-ddqn"), "paper", runs_dir=tmp_path,
                                 scenario_dirs=dirs)  # fmt: skip
    assert [s.settings.out for s in ours.sweeps] == [s.settings.out for s in theirs.sweeps]
    assert cfg.forecast_settings("quick", {}).stgcn_epochs == 10
    # one incidents file per city: the budget's, which the held-out shifts replay, and the
    # forecasts fit on; the forecast block keeps only where each city's history starts
    medium = {
        s.city.scenario: s.settings.incidents_file
        for s in study_config.expand(
            cfg, "medium", runs_dir=tmp_path, scenario_dirs=fake_city_dirs(cfg, "medium", tmp_path)
        ).sweeps
    }
    cities = cfg.forecast_settings("medium", medium).cities
    assert cities["seattle-downtown"].incidents == str(tmp_path / "data/seattle/incidents.parquet")
    assert cities["dc-downtown"].history_start == "2024-01-01"
    text = cfg.path.read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("sources: [uniform, hour_of_week, long_term, stgcn, oracle]",
                                "sources: [uniform, stgcn]"))  # fmt: skip
    with pytest.raises(study_config.StudyConfigError, match="bad.yaml: forecast.sources needs"):
        study_config.load(bad)
    bad.write_text(text.replace('history_start: "2020-01-01"', 'since: "2020-01-01"'))
    with pytest.raises(study_config.StudyConfigError, match="forecast.cities.seattle-downtown"):
        study_config.load(bad)
    bad.write_text(
        text.replace(
            'seattle-downtown: {history_start: "2020-01-01"}',
            'seattle-downtown: {history_start: "2020-01-01", incidents: [x.csv]}',
        )
    )
    with pytest.raises(study_config.StudyConfigError, match="budget's cities.<city>.incidents"):
        study_config.load(bad)


def test_share_of_the_oracles_margin_by_hand() -> None:
    """Per shift uniform 1, 1; the source 2, 3; the oracle 4, 5: (2.5 − 1) ÷ (4.5 − 1)."""
    from experiments.study_tables import _margin_share

    def rows(source: str, values: list[float]) -> list[dict]:
        return [{"algo": "risk-tour", "run_seed": "", "episode": k, "forecaster": source,
                 "intercepted": v} for k, v in enumerate(values)]  # fmt: skip

    by = {"uniform": rows("uniform", [1, 1]), "stgcn": rows("stgcn", [2, 3]),
          "oracle": rows("oracle", [4, 5])}  # fmt: skip
    cell, share, lo, hi = _margin_share(
        by, "risk-tour", "intercepted", "stgcn", "oracle", "uniform"
    )
    assert share == pytest.approx(1.5 / 3.5) and lo <= share <= hi and cell.startswith("42.9 %")
    assert _margin_share(by, "risk-tour", "intercepted", "oracle", "oracle", "uniform")[1] == 1.0
    by["oracle"] = rows("oracle", [1, 0.5])  # no margin: no share
    assert np.isnan(_margin_share(by, "risk-tour", "intercepted", "stgcn", "oracle", "uniform")[1])
