"""PatrolEnv on the real synthetic city in real SUMO: API, semantics, determinism."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

import patrol_sim  # noqa: F401  (registers the gym ids)
from patrol_sim.env import PATROL_ID, EnvConfig, PatrolEnv
from patrol_sim.risk import RiskTableError


@pytest.fixture
def quiet_env(synthetic_build: Path):
    """No background traffic: control semantics alone, milliseconds per decision."""
    env = PatrolEnv(synthetic_build, background_traffic=False)
    yield env
    env.close()


def _rollout(env: PatrolEnv, seed: int, n: int, *, policy_seed: int = 0) -> list[tuple]:
    rng = np.random.default_rng(policy_seed)
    obs, info = env.reset(seed=seed)
    out = [(info["edge"], info["sim_time"], 0.0, obs["observation"].tobytes())]
    for _ in range(n):
        a = int(rng.choice(np.flatnonzero(obs["action_mask"])))
        obs, r, term, trunc, info = env.step(a)
        out.append((info["edge"], info["sim_time"], r, obs["observation"].tobytes()))
        if term or trunc:
            break
    return out


def test_gymnasium_check_env(quiet_env: PatrolEnv) -> None:
    check_env(quiet_env, skip_render_check=True)


def test_registered_ids(synthetic_build: Path) -> None:
    env = gym.make("PatrolTestbed/Patrol-v0", scenario=synthetic_build, background_traffic=False)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()
    paper = gym.make(
        "PatrolTestbed/PatrolPaper-v0", scenario=synthetic_build, background_traffic=False
    )
    obs, _ = paper.reset(seed=0)
    inner = paper.unwrapped
    n_nodes = len(inner.road.node_ids)
    assert obs["observation"].shape == (n_nodes + len(inner.observation_fn.zone_risk.keys) + 5,)
    assert obs["observation"][:n_nodes].sum() == 1.0  # one-hot junction
    paper.close()


def test_decisions_only_at_junctions_with_choice(quiet_env: PatrolEnv) -> None:
    obs, info = quiet_env.reset(seed=1)
    for _ in range(40):
        assert len(quiet_env.exits()) >= 2
        mask = obs["action_mask"].astype(bool)
        n_exits = len(quiet_env.exits())
        assert mask[: 2 * n_exits].all() and not mask[2 * n_exits : 2 * quiet_env.K].any()
        assert mask[2 * quiet_env.K :].all()  # dwell is always allowed
        obs, _, term, trunc, info = quiet_env.step(0)
        assert info["elapsed_s"] > 0
        assert not (term or trunc)


def test_same_seed_same_episode_with_traffic(synthetic_build: Path) -> None:
    env = PatrolEnv(synthetic_build)
    try:
        a = _rollout(env, seed=7, n=40)
        b = _rollout(env, seed=7, n=40)
        c = _rollout(env, seed=8, n=40)
    finally:
        env.close()
    assert a == b  # trajectories, times, rewards, observations bit for bit
    assert a != c
    assert env.backend.starts == 1 and env.backend.loads == 2  # reset reloads, never relaunches


def test_traci_and_libsumo_give_the_same_trajectory(synthetic_build: Path) -> None:
    lib = PatrolEnv(synthetic_build, backend="libsumo")
    tra = PatrolEnv(synthetic_build, backend="traci")
    try:
        assert _rollout(lib, seed=3, n=30) == _rollout(tra, seed=3, n=30)
    finally:
        lib.close()
        tra.close()


def test_second_libsumo_env_in_one_process_is_refused(
    quiet_env: PatrolEnv, synthetic_build: Path
) -> None:
    quiet_env.reset(seed=0)
    other = PatrolEnv(synthetic_build, background_traffic=False)
    with pytest.raises(RuntimeError, match="one simulation per process"):
        other.reset(seed=0)
    other.close()


def test_invalid_actions_are_mapped_and_counted(quiet_env: PatrolEnv) -> None:
    obs, _ = quiet_env.reset(seed=2)
    mask = obs["action_mask"].astype(bool)
    n_exits = len(quiet_env.exits())
    bad = int(np.flatnonzero(~mask)[-1])  # the widest slot's scan action: beyond every exit
    assert bad == 2 * quiet_env.K - 1
    obs, _, _, _, info = quiet_env.step(bad)
    # mapped to the nearest valid slot (the last exit), keeping the scan flag
    assert info["invalid_action"] and info["mapped_action"] == 2 * (n_exits - 1) + 1
    assert mask[info["mapped_action"]]
    obs, _, _, _, info = quiet_env.step(10_000)
    assert info["invalid_action"]
    obs, _, _, _, info = quiet_env.step(-3)
    assert info["invalid_action"]
    assert quiet_env.stats["invalid_actions"] == 3


def test_dwell_stops_for_the_dwell_time(quiet_env: PatrolEnv) -> None:
    """The macro step is the drive to the block's end, then dwell_s; then the patrol drives on."""
    _, start = quiet_env.reset(seed=4)
    dwell = 2 * quiet_env.K
    _, _, _, _, info = quiet_env.step(dwell)
    assert quiet_env.stats["dwells"] == 1 and info["edge"] == start["edge"]
    # the drive to the stop covers at most the block (the shortest free-flow time at 60 km/h
    # and twice the time at a quarter of the block's limit bound it)
    length = float(quiet_env.road.length[quiet_env.current_edge()])
    limit = float(quiet_env.road.speed[quiet_env.current_edge()])
    drive_s = info["elapsed_s"] - quiet_env.cfg.dwell_s
    assert 0.0 < drive_s <= 2 * length / (0.25 * limit)
    exits = quiet_env.exits()
    n_visits = len(quiet_env.visits)
    quiet_env.step(0)  # drive on from the dwell, onto exit 0
    t_first, first = quiet_env.visits[n_visits]
    assert first == exits[0]
    assert t_first - info["sim_time"] < 10.0  # at once: the patrol stood 1 m before it


def test_scan_caps_speed(quiet_env: PatrolEnv) -> None:
    quiet_env.reset(seed=5)
    quiet_env.step(1)  # slot 0 with scan
    speed_cap = quiet_env.vehicle.conn.vehicle.getMaxSpeed
    assert speed_cap(PATROL_ID) == pytest.approx(quiet_env.cfg.scan_speed)
    quiet_env.step(0)
    assert speed_cap(PATROL_ID) == pytest.approx(quiet_env.vehicle.vmax)


def test_empty_tank_terminates_with_penalty(synthetic_build: Path) -> None:
    env = PatrolEnv(synthetic_build, background_traffic=False, tank_l=0.2, refuel_threshold=0.0)
    try:
        obs, _ = env.reset(seed=0)
        term = trunc = False
        while not (term or trunc):
            obs, r, term, trunc, info = env.step(0)
        assert term and not trunc
        assert info["ran_dry"] and info["episode"]["ran_dry"]
        assert r < -env.cfg.reward.dry / 2
        assert info["episode"]["fuel_l"] == pytest.approx(0.2, rel=1e-9)  # the tank, no more
    finally:
        env.close()


def test_low_tank_drives_to_a_station_and_refuels(synthetic_build: Path) -> None:
    env = PatrolEnv(synthetic_build, background_traffic=False, tank_l=0.6, refuel_threshold=0.5)
    try:
        env.reset(seed=0)
        for _ in range(300):
            _, _, term, trunc, info = env.step(0)
            if env.stats["refuels"]:
                break
        assert env.stats["refuels"] >= 1 and not term
        assert env.fuel_l > 0.5 * env.tank_l
        assert info["edge"] in {st.edge for st in env.scenario.stations}
    finally:
        env.close()


def test_shift_end_truncates_with_metrics(quiet_env: PatrolEnv) -> None:
    obs, _ = quiet_env.reset(seed=6, options={"shift": "DAY", "date": "2024-10-05"})
    term = trunc = False
    while not (term or trunc):
        obs, _, term, trunc, info = quiet_env.step(0)
    assert trunc and not term
    ep = info["episode"]
    assert ep["sim_hours"] == pytest.approx(8.0, abs=0.01)
    assert ep["date"] == "2024-10-05" and ep["shift"] == "DAY"
    for key in ("km", "fuel_l", "refuels", "risk_covered", "idleness_top_avg_min",
                "idleness_top_worst_min", "intercepted", "invalid_actions", "teleports"):  # fmt: skip
        assert key in ep
    assert ep["km"] > 20
    # litres drained: the tank's level plus what refuels put back, at a petrol car's urban rate
    # (the rate itself is checked against SUMO's own output in test_env_semantics)
    assert 4.0 < 100 * ep["fuel_l"] / ep["km"] < 15.0
    if ep["refuels"] == 0:
        assert ep["fuel_l"] == pytest.approx(quiet_env.tank_l - info["fuel_l"], rel=1e-9)
    assert ep["idleness_top_worst_min"] <= 480.0 + 1e-6
    with pytest.raises(RuntimeError, match="call reset"):
        quiet_env.step(0)


def test_removed_patrol_is_reinserted_and_counted(quiet_env: PatrolEnv) -> None:
    quiet_env.reset(seed=9)
    quiet_env.step(0)
    quiet_env.vehicle.remove()  # as SUMO does after a teleport to the route's end
    obs, _, term, trunc, info = quiet_env.step(0)
    assert quiet_env.stats["reinsertions"] == 1
    assert not term and quiet_env.vehicle.present()


def test_risk_table_not_covering_the_episode_is_refused(quiet_env: PatrolEnv) -> None:
    with pytest.raises(RiskTableError, match="no risk for the EVENING shift of 2025-06-01"):
        quiet_env.reset(seed=0, options={"date": "2025-06-01"})


def test_risk_table_naming_unknown_edges_is_refused(synthetic_copy: Path) -> None:
    path = synthetic_copy / "risk" / "edge_risk.parquet"
    df = pd.read_parquet(path)
    df.loc[0, "edge_id"] = "ghost_edge"
    df.to_parquet(path)
    with pytest.raises(RiskTableError, match="not drivable edges.*ghost_edge"):
        PatrolEnv(synthetic_copy)


def test_gnss_zone_lowers_confidence(synthetic_build: Path) -> None:
    cfg = EnvConfig.from_dict(
        {"background_traffic": False,
         "telemetry": {"gnss_zones": [{"lat": 40.0, "lon": -76.0, "radius_m": 5000, "confidence": 0.2}]}}
    )  # fmt: skip
    env = PatrolEnv(synthetic_build, cfg)
    try:
        obs, _ = env.reset(seed=0)
        gamma = obs["observation"][(env.K + 1) * 4]
        assert gamma <= 0.2
    finally:
        env.close()


def test_incidents_replayed_from_file_are_intercepted(synthetic_copy: Path, tmp_path: Path) -> None:
    """An incident planted on the patrol's start edge at shift start is caught."""
    env = PatrolEnv(synthetic_copy, background_traffic=False, incidents="none")
    obs, info = env.reset(seed=0, options={"date": "2024-10-02"})
    start = env.road.index[info["edge"]]
    x, y = env.road.mid_xy[start]
    lon, lat = env.road.xy_to_lonlat(np.array([x]), np.array([y]))
    env.close()
    t = pd.Timestamp("2024-10-02 15:00:01", tz="America/New_York")
    pd.DataFrame({"time": [t], "lat": lat, "lon": lon, "severity": [3.0]}).to_parquet(
        tmp_path / "inc.parquet"
    )
    env = PatrolEnv(
        synthetic_copy, background_traffic=False, incidents_file=str(tmp_path / "inc.parquet")
    )
    try:
        env.reset(seed=0, options={"date": "2024-10-02", "start_edge": info["edge"]})
        _, r, _, _, step_info = env.step(0)
        assert env.stats["intercepted"] == 1 and step_info["intercepted"] == 3.0
    finally:
        env.close()
