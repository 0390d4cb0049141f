"""traffic='replay': a recorded shift's edge speeds replayed in a patrol-only simulation."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from patrol_sim.env import PatrolEnv
from patrol_sim.traffic import (
    MIN_REPLAY_SPEED,
    TRAFFIC_DIR,
    TrafficRecordingError,
    congestion_factor,
    read_edgedata,
    record_traffic,
)

SHIFT = "MIDNIGHT"  # the lightest shift: the recording run takes seconds


@pytest.fixture(scope="module")
def recorded(synthetic_build: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the synthetic city with a recording of its MIDNIGHT shift."""
    dst = tmp_path_factory.mktemp("replay") / "synthetic"
    shutil.copytree(synthetic_build, dst)
    record_traffic(dst, shifts=[SHIFT], period_s=600, seed=0)
    return dst


def _rollout(env: PatrolEnv, seed: int, n: int) -> list[tuple]:
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=seed)
    out = [(info["edge"], info["sim_time"], 0.0, obs["observation"].tobytes())]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
        out.append((info["edge"], info["sim_time"], r, obs["observation"].tobytes()))
        if term or trunc:
            break
    return out


def _sumo_speed(env: PatrolEnv, j: int) -> float:
    return float(env.backend.conn.lane.getMaxSpeed(env.road.lanes[j][0]))


@pytest.mark.parametrize("obs_mode", ["local", "paper"])
def test_recording_round_trips_into_the_edges_speeds(recorded: Path, obs_mode: str) -> None:
    """Record -> replay: the edges the patrol drives and sees carry the recorded speeds.

    (The env sets them lazily, on the patrol's route and, in ``local`` observations,
    on the exits whose travel time it observes.)
    """
    table = read_edgedata(recorded / TRAFFIC_DIR / f"{SHIFT}.edgedata.xml.gz")
    factor = congestion_factor(table)
    env = PatrolEnv(recorded, traffic="replay", shift=SHIFT, incidents="none", obs_mode=obs_mode)
    try:
        env.reset(seed=0)
        free, ids = env.road.speed, env.road.ids
        seen = env.exits() if obs_mode == "local" else []
        slowed = checked = 0
        for _ in range(200):
            k = int((env.t - env.t0) // 600)
            rows = (table["begin"] == env.t0 + k * 600).to_numpy()
            recorded_k = dict(zip(table["edge_id"][rows], factor[rows], strict=True))
            for j in [env.current_edge(), *seen]:
                f = recorded_k.get(ids[j])
                expected = free[j] if f is None else max(f * free[j], MIN_REPLAY_SPEED)
                assert _sumo_speed(env, j) == pytest.approx(expected, rel=1e-9), (k, ids[j])
                slowed += int(expected < free[j] - 1e-6)
                checked += 1
            env.step(0)
            seen = env.exits() if obs_mode == "local" else []
        assert env.t - env.t0 > 1200  # three intervals at least
        assert slowed > 0 and checked >= 200  # the recording did slow edges the patrol drove
    finally:
        env.close()


def test_replay_keeps_the_gymnasium_contract(recorded: Path) -> None:
    env = PatrolEnv(recorded, traffic="replay", shift=SHIFT)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_replay_same_seed_same_episode(recorded: Path) -> None:
    env = PatrolEnv(recorded, traffic="replay", shift=SHIFT)
    try:
        a, b, c = _rollout(env, 5, 60), _rollout(env, 5, 60), _rollout(env, 6, 60)
    finally:
        env.close()
    assert a == b
    assert a != c


def test_replay_is_slower_than_no_traffic_where_the_recording_is(recorded: Path) -> None:
    """The same seed and actions: replay's congested edges take longer than empty ones."""
    times = {}
    for mode in ("none", "replay"):
        env = PatrolEnv(recorded, traffic=mode, shift=SHIFT, incidents="none")
        try:
            times[mode] = _rollout(env, 2, 150)[-1][1]
        finally:
            env.close()
    # not the same path once the timing differs, but the same number of decisions
    assert times["replay"] > times["none"]


def test_missing_recording_is_refused(synthetic_copy: Path) -> None:
    with pytest.raises(TrafficRecordingError, match="no traffic recording.*patrol nets traffic"):
        PatrolEnv(synthetic_copy, traffic="replay")


def test_stale_recording_is_refused(recorded: Path, tmp_path: Path) -> None:
    copy = tmp_path / "synthetic"
    shutil.copytree(recorded, copy)
    routes = next(copy.glob("*.rou.xml"))
    routes.write_text(routes.read_text() + "<!-- edited by hand -->\n")
    with pytest.raises(TrafficRecordingError, match=f"stale: {routes.name} changed.*nets traffic"):
        PatrolEnv(copy, traffic="replay")


def test_unrecorded_shift_is_refused(recorded: Path) -> None:
    env = PatrolEnv(recorded, traffic="replay", shift="DAY")
    try:
        with pytest.raises(TrafficRecordingError, match=f"has shifts \\['{SHIFT}'\\], not DAY"):
            env.reset(seed=0)
    finally:
        env.close()


def test_traffic_setting_is_checked(synthetic_build: Path) -> None:
    with pytest.raises(ValueError, match="traffic must be"):
        PatrolEnv(synthetic_build, traffic="meso")
    with pytest.raises(ValueError, match="contradicts"):
        PatrolEnv(synthetic_build, traffic="replay", background_traffic=False)
    assert PatrolEnv(synthetic_build, background_traffic=False).traffic == "none"


def test_travel_times_now_read_the_replayed_speeds(recorded: Path) -> None:
    """The risk tour's routing view (every edge) sees the recording, not the free limits."""
    table = read_edgedata(recorded / TRAFFIC_DIR / f"{SHIFT}.edgedata.xml.gz")
    factor = congestion_factor(table)
    env = PatrolEnv(recorded, traffic="replay", shift=SHIFT, incidents="none")
    try:
        env.reset(seed=1)
        for _ in range(20):
            env.step(0)
        k = int((env.t - env.t0) // 600)
        rows = (table["begin"] == env.t0 + k * 600).to_numpy()
        free, index = env.road.speed, env.road.index
        expected = free.copy()
        for e, f in zip(table["edge_id"][rows], factor[rows], strict=True):
            if e in index:
                expected[index[e]] = max(f * free[index[e]], MIN_REPLAY_SPEED)
        tt = env.travel_times_now()
        empty = np.ones(env.road.n_edges, dtype=bool)
        empty[env.current_edge()] = False  # SUMO times the patrol's own edge by its speed
        np.testing.assert_allclose(tt[empty], (env.road.length / expected)[empty], rtol=1e-6)
        assert (expected < free - 1e-6).any()
    finally:
        env.close()


def test_a_shift_replays_the_same_whichever_shifts_are_recorded_beside_it(
    recorded: Path, tmp_path: Path
) -> None:
    """Recording DAY beside MIDNIGHT (as the cities bench does to the experiments' EVENING-only
    recordings) must not move MIDNIGHT's replayed speeds: each shift's uncongested speeds come
    from its own intervals."""
    from patrol_sim.scenario import load_scenario
    from patrol_sim.traffic import SpeedReplay, read_recording

    copy = tmp_path / "synthetic"
    shutil.copytree(recorded, copy)

    def speeds(shift: str) -> np.ndarray:
        meta, table = read_recording(load_scenario(copy))
        edges = sorted(set(table["edge_id"]))
        return SpeedReplay(meta, table, edges, np.full(len(edges), 15.0)).shift_speeds(shift)

    alone = speeds(SHIFT)
    record_traffic(copy, shifts=["DAY"], period_s=600, seed=0, hours=1.0)
    assert sorted(read_recording(load_scenario(copy))[0]["shifts"]) == ["DAY", SHIFT]
    assert (speeds("DAY") < 15.0).any()  # DAY's own traffic is there
    np.testing.assert_array_equal(speeds(SHIFT), alone)
