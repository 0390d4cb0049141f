"""What PatrolEnv computes, proven on a hand-made crossroads in real SUMO.

Every junction of the crossroads (tests/testkit.py) has at least two exits, so
each macro step enters exactly one edge at ``info["sim_time"]``: rewards,
idleness and interception can be computed by hand from the public ``info``
and compared with what the env says.
"""

from __future__ import annotations

import datetime as dt
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sumolib
from testkit import BLOCK_M, SPEED_MS, STATION_EDGE, TZ, WEST_IN, crossroads_net

from patrol_io.sumo_home import binary, sumo_env
from patrol_sim.env import PatrolEnv
from patrol_sim.incidents import EpisodeIncidents, InterceptionTracker
from patrol_sim.reward import RewardWeights, StepAccount

DATE = "2024-10-01"
T0 = 15 * 3600.0  # the EVENING shift starts at 15:00 local = SUMO second 54 000
ONLY = dict.fromkeys(
    ("coverage", "revisit", "fuel_per_l", "time_per_h", "intercept", "dry"), 0.0
)  # every weight off: a test switches on the term it checks


def _weights(**on: float) -> RewardWeights:
    return RewardWeights(**{**ONLY, **on})


def _edge_names(env: PatrolEnv, indices: list[int]) -> list[str]:
    return [env.road.ids[j] for j in indices]


# ---------------------------------------------------------------- actions


EXITS_FROM_WEST = {  # eastbound into the centre
    0: "n1_1-n1_2",  # sharpest left: north
    1: "n1_1-n2_1",  # straight: east
    2: "n1_1-n1_0",  # right: south
    3: "n1_1-n0_1",  # U-turn: back west
}


@pytest.mark.parametrize("scan", [0, 1])
def test_slot_s_drives_onto_exit_s(crossroads_env, scan: int) -> None:
    """Slot 0 is the sharpest left, then straight, right, and the U-turn last."""
    env = crossroads_env()
    for slot, expected in EXITS_FROM_WEST.items():
        obs, info = env.reset(seed=0, options={"date": DATE})
        assert info["edge"] == WEST_IN
        assert _edge_names(env, env.exits()) == list(EXITS_FROM_WEST.values())
        mask = obs["action_mask"].astype(bool)
        assert mask.tolist() == [True] * 8 + [False] * (2 * env.K - 8) + [True, True]
        _, _, _, _, info = env.step(2 * slot + scan)
        assert not info["invalid_action"]
        assert info["edge"] == expected  # the patrol entered the edge the slot names


def test_corner_exits_are_the_turn_and_the_u_turn(crossroads_env) -> None:
    """At a corner (two exits) the mask opens slots 0-1 and dwell; slot 1 is the U-turn."""
    env = crossroads_env()
    env.reset(seed=0, options={"date": DATE})
    _, _, _, _, info = env.step(2)  # straight, east
    _, _, _, _, info = env.step(0)  # left at n2_1: north, onto the edge into corner n2_2
    assert info["edge"] == "n2_1-n2_2"
    assert _edge_names(env, env.exits()) == ["n2_2-n1_2", "n2_2-n2_1"]
    assert env.action_masks().tolist() == [True] * 4 + [False] * (2 * env.K - 4) + [True, True]
    _, _, _, _, info = env.step(2)
    assert info["edge"] == "n2_2-n2_1"


# ----------------------------------------------------------------- reward


def test_reward_of_a_hand_built_macro_step() -> None:
    """Two edges entered, fuel, time, an interception, the tank dry: each term by hand."""
    w = RewardWeights()  # the documented defaults
    acct = StepAccount()
    acct.traversal(w, risk_per_h=2.0, idle_s=1800.0)  # 2/h x 0.5 h unwatched = 1.0
    acct.traversal(w, risk_per_h=2.0, idle_s=10_000.0)  # capped at 2 h: 4.0
    acct.traversal(w, risk_per_h=0.0, idle_s=300.0)  # 5 min after the last pass: revisit 2/3
    acct.traversal(w, risk_per_h=0.0, idle_s=900.0)  # at the window's end: no penalty
    assert acct.covered == pytest.approx(5.0)
    assert acct.revisit == pytest.approx(2.0 / 3.0)
    acct.covered += 3.6 * 600.0 / 3600.0  # a 10-minute dwell on a 3.6/h block: 0.6
    acct.fuel_l, acct.hours, acct.intercepted, acct.ran_dry = 0.5, 0.25, 3.0, True
    expected = 100 * 5.6 - 0.05 * (2 / 3) - 0.2 * 0.5 - 0.5 * 0.25 + 5 * 3.0 - 50
    assert acct.reward(w) == pytest.approx(expected)
    assert StepAccount().reward(w) == 0.0


def test_interception_tracker_radius_window_and_once() -> None:
    inc = EpisodeIncidents(
        t=np.array([0.0, 0.0, 10.0]),
        x=np.array([0.0, 50.0, 0.0]),
        y=np.zeros(3),
        severity=np.array([1.0, 2.0, 4.0]),
        edge=np.full(3, -1),
    )
    tr = InterceptionTracker(inc, window_s=60.0)
    assert tr.update(5.0, 0.0, 40.0, radius=40.0) == 1.0  # exactly on the radius: caught
    assert tr.update(6.0, 0.0, 0.0, radius=40.0) == 0.0  # not twice; the 50 m one is out
    assert tr.update(9.0, 10.0, 0.0, radius=40.0) == 2.0  # 40 m: caught; #2 not yet occurred
    assert tr.update(71.0, 0.0, 0.0, radius=40.0) == 0.0  # #2 occurred at 10: 61 s > window
    tr2 = InterceptionTracker(inc, window_s=60.0)
    # at 70 s, #0 and #1 (70 s old) expired unseen; #2, exactly 60 s old, is still open
    assert tr2.update(70.0, 0.0, 0.0, radius=1.0) == 4.0
    assert tr2.caught.tolist() == [False, False, True]


def _drive(env: PatrolEnv, actions: list[int], *, seed: int = 0) -> list[dict]:
    """Infos of the reset and each step, each with the step's reward."""
    _, info = env.reset(seed=seed, options={"date": DATE})
    out = [dict(info, reward=0.0)]
    for a in actions:
        _, r, term, trunc, info = env.step(a)
        out.append(dict(info, reward=r))
        assert not (term or trunc)
    return out


def _random_walk(n: int, seed: int = 3) -> list[int]:
    """Exit slots 0-1 (every junction has two), with and without scan."""
    return [int(a) for a in np.random.default_rng(seed).integers(0, 4, size=n)]


def test_coverage_is_risk_times_capped_idleness_on_each_entered_edge(crossroads_env) -> None:
    rho = {"n1_1-n2_1": 3.6, "n2_1-n1_1": 1.8, "n1_1-n0_1": 7.2, WEST_IN: 0.9}
    cap = 60.0
    env = crossroads_env(
        {"risk": rho}, reward=_weights(coverage=2.0, idle_cap_s=cap), dwell_s=120.0
    )
    # east, U-turn, straight west, U-turn, straight east, U-turn, ... : the same edges again
    steps = _drive(env, [2, 4, 2, 4, 2, 4, 2, 4] + _random_walk(30))
    last = dict.fromkeys(env.road.ids, T0)
    capped = 0
    for info in steps[1:]:
        e, t = info["edge"], info["sim_time"]
        idle = t - last[e]
        capped += idle > cap
        expected = 2.0 * rho.get(e, 0.0) * min(idle, cap) / 3600.0
        assert info["reward"] == pytest.approx(expected, rel=1e-6, abs=1e-12), e
        assert info["covered"] == pytest.approx(expected / 2.0, rel=1e-6, abs=1e-12)
        last[e] = t
    assert 0 < capped < len(steps) - 1  # both sides of the cap were exercised
    np.testing.assert_allclose(
        env.idleness_now(), env.t - np.array([last[e] for e in env.road.ids])
    )


def test_revisit_penalty_inside_its_window_only(crossroads_env) -> None:
    window = 45.0
    env = crossroads_env(reward=_weights(revisit=3.0, revisit_window_s=window))
    steps = _drive(env, [2, 4, 2, 4, 2, 4] + _random_walk(30, seed=5))
    last = dict.fromkeys(env.road.ids, T0)
    inside = outside = 0
    for info in steps[1:]:
        e, t = info["edge"], info["sim_time"]
        idle = t - last[e]
        inside += idle < window
        outside += idle >= window
        assert info["reward"] == pytest.approx(-3.0 * max(0.0, 1.0 - idle / window), abs=1e-12)
        last[e] = t
    assert inside and outside


def test_time_cost_is_elapsed_hours(crossroads_env) -> None:
    env = crossroads_env(reward=_weights(time_per_h=0.5))
    steps = _drive(env, [2, 2 * env.K] + _random_walk(10))  # a dwell among the drives
    for info in steps[1:]:
        assert info["elapsed_s"] > 0
        assert info["reward"] == pytest.approx(-0.5 * info["elapsed_s"] / 3600.0, rel=1e-12)


def test_fuel_cost_is_litres_drained(crossroads_env) -> None:
    env = crossroads_env(reward=_weights(fuel_per_l=0.2))
    steps = _drive(env, _random_walk(12))
    for before, info in zip(steps, steps[1:], strict=False):
        used = before["fuel_l"] - info["fuel_l"]
        assert used > 0
        assert info["reward"] == pytest.approx(-0.2 * used, rel=1e-9)
    assert env.episode_metrics()["fuel_l"] == pytest.approx(env.tank_l - steps[-1]["fuel_l"])


def test_running_dry_costs_the_penalty_and_terminates(crossroads_env) -> None:
    env = crossroads_env(reward=_weights(dry=50.0), tank_l=0.05, refuel_threshold=0.0)
    env.reset(seed=0, options={"date": DATE})
    rewards, term, trunc = [], False, False
    while not (term or trunc):
        _, r, term, trunc, info = env.step(0)
        rewards.append(r)
    assert term and not trunc  # terminated (no value beyond), not truncated
    assert rewards[-1] == -50.0 and all(r == 0.0 for r in rewards[:-1])
    assert info["ran_dry"] and info["fuel_l"] == 0.0
    assert info["episode"]["ran_dry"] and info["episode"]["fuel_l"] == pytest.approx(0.05)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)


# ------------------------------------------------------------------ dwell


def test_dwell_length_credit_and_the_block_counts_as_patrolled(crossroads_env) -> None:
    rho = 3.6
    dwell_s = 200.0
    env = crossroads_env(
        {"risk": dict.fromkeys(EXITS_FROM_WEST.values(), rho) | {WEST_IN: rho}},
        reward=_weights(coverage=1.0, idle_cap_s=1e9),
        dwell_s=dwell_s,
        record_every_s=1.0,
    )
    env.reset(seed=0, options={"date": DATE})
    _, _, _, _, entered = env.step(2)  # onto n1_1-n2_1
    _, r, _, _, info = env.step(2 * env.K)  # dwell at the end of the block
    assert info["edge"] == entered["edge"] == "n1_1-n2_1"
    assert env.stats["dwells"] == 1
    # the patrol stands where the dwell ended from the step it stopped (the env sees it stopped
    # then and counts dwell_s from there) to the step the dwell ends: dwell_s, to the second
    traj = env.trajectory()
    still = traj[np.hypot(*(traj[:, 1:] - traj[-1, 1:]).T) < 0.01, 0]
    stopped_at = still[0]
    assert still[-1] - stopped_at == dwell_s and still[-1] == info["sim_time"]
    # the macro step is the drive to the end of the block (< 200 m, under two blocks' time at
    # the limit), then the dwell itself
    assert 0.0 < stopped_at - entered["sim_time"] < 2 * BLOCK_M / SPEED_MS
    assert info["elapsed_s"] == stopped_at - entered["sim_time"] + dwell_s
    # the credit is the risk watched while stopped: rho x dwell time, nothing else
    assert r == pytest.approx(rho * dwell_s / 3600.0, rel=1e-6)
    # the block was patrolled until the dwell ended: its idleness restarts there
    assert env.idleness_now()[env.current_edge()] == 0.0
    _, r2, _, _, after = env.step(2)  # drive on: right turn off the dwelled block
    # the stop is over: the patrol, 1 m before the junction, is on the exit within seconds
    assert after["edge"] == "n2_1-n2_0" and after["elapsed_s"] < 10.0
    assert r2 == 0.0  # a riskless block: nothing more for the dwell


def test_dwell_is_cut_and_credited_at_the_end_of_the_shift(crossroads_env, tmp_path: Path) -> None:
    env = crossroads_env(
        {"risk": {"n1_1-n2_1": 3.6}}, reward=_weights(coverage=1.0, idle_cap_s=1e9), dwell_s=1e6
    )
    env.reset(seed=0, options={"date": DATE})
    _, _, _, _, entered = env.step(2)
    _, r, term, trunc, info = env.step(2 * env.K)
    assert trunc and not term
    assert info["sim_time"] == T0 + 8 * 3600
    stopped_from = info["sim_time"] - info["elapsed_s"]  # at most one block's drive before
    assert r == pytest.approx(3.6 * (info["sim_time"] - stopped_from) / 3600.0, rel=0.01)
    assert info["episode"]["sim_hours"] == pytest.approx(8.0)


# ---------------------------------------------------------- interception


def _point(net: sumolib.net.Net, edge: str, *, along: float, left_m: float = 0.0):
    """(lon, lat) at ``along`` (share of the edge) and ``left_m`` to the left of its lane."""
    shape = np.asarray(net.getEdge(edge).getLanes()[0].getShape())
    a, b = shape[0], shape[-1]
    d = (b - a) / np.linalg.norm(b - a)
    p = a + along * (b - a) + left_m * np.array([-d[1], d[0]])
    return net.convertXY2LonLat(float(p[0]), float(p[1]))


def _incidents_file(path: Path, rows: list[tuple[float, tuple[float, float], float]]) -> str:
    """Incidents at (seconds after the shift start, (lon, lat), severity)."""
    start = pd.Timestamp(f"{DATE} 15:00", tz=TZ)
    pd.DataFrame(
        {
            "time": [start + pd.Timedelta(seconds=s) for s, _, _ in rows],
            "lon": [p[0] for _, p, _ in rows],
            "lat": [p[1] for _, p, _ in rows],
            "severity": [sev for _, _, sev in rows],
        }
    ).to_parquet(path)
    return str(path)


@pytest.fixture
def west_incidents(tmp_path: Path) -> str:
    """On the start edge: one on the road, one 60 m off it, one 100 m off it."""
    net = sumolib.net.readNet(str(crossroads_net(tmp_path / "net")))
    mid = {k: _point(net, WEST_IN, along=0.5, left_m=k) for k in (0.0, 60.0, 100.0)}
    return _incidents_file(
        tmp_path / "inc.parquet",
        [(1.0, mid[0.0], 1.0), (1.0, mid[60.0], 10.0), (1.0, mid[100.0], 100.0)],
    )


@pytest.mark.parametrize(("action", "caught"), [(2, 1.0), (3, 11.0)])
def test_interception_radius_and_scan_radius(
    crossroads_env, west_incidents: str, action: int, caught: float
) -> None:
    """Within 40 m is caught; 60 m off the road only when scanning (80 m); 100 m never."""
    env = crossroads_env(
        incidents="replay", incidents_file=west_incidents, reward=_weights(intercept=5.0)
    )
    env.reset(seed=0, options={"date": DATE})
    _, r, _, _, info = env.step(action)
    assert info["intercepted"] == caught
    assert r == 5.0 * caught
    # back over the same spot within the window: nothing is counted twice
    for a in (4, 2, 4):  # U-turn at the centre onto the westbound lane, U-turn, ...
        _, r, _, _, info = env.step(a)
        assert info["intercepted"] == 0.0 and r == 0.0
    m = env.episode_metrics()
    assert m["incidents"] == 3 and m["intercepted"] == int(caught > 1) + 1
    assert env.stats["intercepted_severity"] == caught


def test_interception_window_at_its_boundary(crossroads_env, west_incidents: str) -> None:
    """The patrol first comes within 40 m of the incident on the road ``age`` s after it
    occurred: a window of exactly ``age`` catches it, a window half a step shorter does not
    (the incident has expired by the one step the patrol is near enough)."""
    env = crossroads_env(incidents="replay", incidents_file=west_incidents, record_every_s=1.0)
    env.reset(seed=0, options={"date": DATE})
    _, _, _, _, info = env.step(2)
    assert info["intercepted"] == 1.0
    on_road = int(np.flatnonzero(env.incidents.severity == 1.0)[0])
    x, y, t_inc = (float(a[on_road]) for a in (env.incidents.x, env.incidents.y, env.incidents.t))
    traj = env.trajectory()
    near = traj[np.hypot(traj[:, 1] - x, traj[:, 2] - y) <= 40.0, 0]
    age = float(near[0] - t_inc)  # when the patrol is first within the radius
    assert 0.0 < age < 20.0  # half a block's drive from the shift's start
    env.close()  # libsumo: one simulation per process; the same scenario again
    for window_s, caught in ((age, 1.0), (age - 0.5, 0.0)):
        again = PatrolEnv(
            env.scenario, background_traffic=False, incidents="replay",
            incidents_file=west_incidents, intercept_window_s=window_s,
        )  # fmt: skip
        try:
            again.reset(seed=0, options={"date": DATE})
            _, _, _, _, info = again.step(2)
        finally:
            again.close()
        assert info["intercepted"] == caught, window_s


def test_incident_during_a_dwell_is_intercepted(crossroads_env, tmp_path: Path) -> None:
    """A dwelling patrol watches its block: an incident there mid-dwell is caught."""
    net = sumolib.net.readNet(str(crossroads_net(tmp_path / "net")))
    end_of_block = _point(net, "n1_1-n2_1", along=0.97)
    inc = _incidents_file(tmp_path / "inc.parquet", [(150.0, end_of_block, 2.0)])
    env = crossroads_env(incidents="replay", incidents_file=inc, dwell_s=300.0)
    env.reset(seed=0, options={"date": DATE})
    _, _, _, _, info = env.step(2)
    assert info["intercepted"] == 0.0
    _, _, _, _, info = env.step(2 * env.K)
    assert info["intercepted"] == 2.0


# --------------------------------------------------------------- fuel


def test_fuel_drained_matches_sumos_fuel_rate_on_the_same_trip(crossroads_env, tmp_path) -> None:
    """The env's litres equal SUMO's own HBEFA fuel output of the same drive (±3 %)."""
    env = crossroads_env()
    steps = _drive(env, [2, 0, 0, 2, 0, 2])
    scenario = env.scenario
    path = [s["edge"] for s in steps]
    env.close()
    depart = steps[0]["sim_time"]  # the env's patrol is on its edge from this second
    routes = tmp_path / "trip.rou.xml"
    routes.write_text(
        f'<routes><vehicle id="p" type="{scenario.patrol.vtype}" depart="{depart}" '
        f'departLane="best" departPos="base" departSpeed="0"><route edges="{" ".join(path)}"/>'
        "</vehicle></routes>"
    )
    out = tmp_path / "emissions.xml"
    subprocess.run(
        [binary("sumo"), "-n", str(scenario.net), "-a", str(scenario.additional[0]),
         "-r", str(routes), "--begin", str(int(depart)), "--emission-output", str(out),
         "--no-step-log", "true", "--no-warnings", "true"],
        check=True, capture_output=True, env=sumo_env(),
    )  # fmt: skip
    rows = [
        (float(ts.get("time")), float(v.get("fuel")), v.get("lane").rsplit("_", 1)[0])
        for ts in ET.parse(out).getroot()
        for v in ts
    ]  # fuel in mg/s, one row per 1 s step
    density = scenario.patrol.fuel_density_g_l
    for k, info in enumerate(steps[1:], start=1):
        entered = next(t for t, _, e in rows if e == path[k])
        sumo_l = sum(f for t, f, _ in rows if t <= entered) / 1000.0 / density
        env_l = env.tank_l - info["fuel_l"]
        assert env_l == pytest.approx(sumo_l, rel=0.03), (k, path[k])


def _trip_at(crossroads_env, step_length: float) -> tuple[list[dict], list[float], float, float]:
    """Infos, odometer km, the dwell's parked seconds and the litres of a fixed trip."""
    env = crossroads_env({"step_length": step_length}, dwell_s=120.0, record_every_s=step_length)
    _, info = env.reset(seed=0, options={"date": DATE})
    assert info["sim_time"] == T0 + step_length  # inserted in one step
    steps, km, parked = [info], [0.0], 0.0
    for a in [2, 0, 0, 2, 2 * env.K, 0, 2, 4, 2, 0, 0, 2]:  # a loop, a dwell, another loop
        n_traj = len(env.trajectory())
        _, _, term, trunc, info = env.step(a)
        assert not (term or trunc)
        steps.append(info)
        km.append(env.stats["km"])
        if a == 2 * env.K:  # samples where the dwell ended: the patrol stood there for ...
            traj = env.trajectory()[n_traj:]
            still = traj[np.hypot(*(traj[:, 1:] - traj[-1, 1:]).T) < 0.01, 0]
            parked = float(still[-1] - still[0])
    return steps, km, parked, env.stats["fuel_l"]


def test_the_same_trip_at_half_and_one_second_steps(crossroads_env) -> None:
    """SUMO at step-length 0.5 s and 1 s, the same decisions: every use of Δt (time, fuel,
    odometer, dwell) must give the same trip within what the discretisation explains."""
    fine, km_fine, parked_fine, litres_fine = _trip_at(crossroads_env, 0.5)
    coarse, km_coarse, parked_coarse, litres_coarse = _trip_at(crossroads_env, 1.0)
    assert [s["edge"] for s in fine] == [s["edge"] for s in coarse]
    # the dwell: the patrol stops, and stands still from that step for dwell_s exactly
    assert parked_fine == parked_coarse == 120.0
    # odometer (km): the trip's distance is the same; a decision is seen at the first step
    # after the patrol entered its edge, by when it has driven less than one step's reach
    # into it (SPEED_MS x 1 s at most, the patrol's speed is capped by the lanes')
    for a, b in zip(km_fine[1:], km_coarse[1:], strict=True):
        assert abs(a - b) * 1000.0 < SPEED_MS * 1.0
    # elapsed time: each macro step is seen up to one step late at either end (< 1.5 s
    # between the two runs), and SUMO's own car-following brakes for junctions a step
    # earlier at 1 s (plain SUMO drives this route's blocks ~0.5 s slower each at 1 s than
    # at 0.5 s): 2.5 s per macro step, 5 % of the trip's time
    for a, b in zip(fine[1:], coarse[1:], strict=True):
        assert a["elapsed_s"] == pytest.approx(b["elapsed_s"], abs=2.5), a["edge"]
    total_fine = sum(s["elapsed_s"] for s in fine)
    total_coarse = sum(s["elapsed_s"] for s in coarse)
    assert total_fine == pytest.approx(total_coarse, rel=0.05)
    # fuel: SUMO's HBEFA rate (mg/s) times Δt, over the same 2.6 km: litres per km agree as
    # the speed profiles do (within 3 %; a rate not scaled by Δt is off by a factor 2)
    assert litres_fine / km_fine[-1] == pytest.approx(litres_coarse / km_coarse[-1], rel=0.03)


def test_low_tank_detours_to_the_station_stops_and_fills_up(crossroads_env) -> None:
    env = crossroads_env(tank_l=0.5, refuel_threshold=0.99, refuel_time_s=240.0, record_every_s=1.0)
    env.reset(seed=0, options={"date": DATE})
    # the first block drains > 1 % of the tank: entering the next one, the env takes over,
    # drives to the station, parks and fills up; the next decision is on the station's edge
    _, _, term, _, info = env.step(2)
    assert not term
    assert env.stats["refuels"] == 1
    assert info["edge"] == STATION_EDGE and info["fuel_l"] == env.tank_l
    assert info["elapsed_s"] > 240.0
    # parked inside the station's parkingArea (60-90 m along its lane) for refuel_time_s
    # standing where the refuel ended from the step it stopped there, for refuel_time_s
    traj = env.trajectory()
    still = traj[np.hypot(*(traj[:, 1:] - traj[-1, 1:]).T) < 0.01]
    assert still[-1, 0] - still[0, 0] == 240.0 and still[-1, 0] == info["sim_time"]
    lane = sumolib.net.readNet(str(env.scenario.net)).getLane(f"{STATION_EDGE}_0")
    pos, _ = sumolib.geomhelper.polygonOffsetAndDistanceToPoint(
        tuple(still[-1, 1:]), lane.getShape()
    )
    assert 60.0 - 1.0 <= pos <= 90.0 + 1.0


# ------------------------------------------------- teleports and removal


def _blockers(specs: list[tuple[str, float, float, float]]) -> str:
    """Routes of vehicles that stop for good: (edge, front position, length, depart)."""
    types = "".join(
        f'<vType id="blk{k}" vClass="passenger" length="{length}" minGap="1"/>'
        for k, (_, _, length, _) in enumerate(specs)
    )
    vehicles = "".join(
        f'<vehicle id="blk{k}" type="blk{k}" depart="{dep}" departPos="{front}" departSpeed="0">'
        f'<route edges="{e}"/><stop lane="{e}_0" endPos="{front}" duration="100000"/></vehicle>'
        for k, (e, front, _, dep) in enumerate(specs)
    )
    return f"<routes>{types}{vehicles}</routes>\n"


def test_a_real_teleport_is_counted_and_survived(crossroads_env) -> None:
    """A car stopped for good mid-block: SUMO teleports the patrol past it after 20 s."""
    env = crossroads_env(
        {"time_to_teleport": 20, "routes_xml": _blockers([("n1_1-n2_1", 150.0, 5.0, T0)])},
        background_traffic=True,
    )
    env.reset(seed=0, options={"date": DATE})
    _, _, _, _, info = env.step(2)  # east, onto the blocked block
    assert info["edge"] == "n1_1-n2_1" and env.stats["teleports"] == 0
    _, _, term, trunc, info = env.step(0)
    assert env.stats["teleports"] == 1 and not (term or trunc)
    assert info["edge"] == "n2_1-n2_2"  # carried on along its route
    assert info["elapsed_s"] > 20.0
    for a in (0, 2, 0, 2, 0):  # west along the north row, south along the west one: unblocked
        _, _, term, trunc, info = env.step(a)
        assert not (term or trunc)
    assert env.episode_metrics()["teleports"] == 1 and info["edge"] == "n0_0-n1_0"


@pytest.mark.parametrize("step_length", [1.0, 0.1])
def test_standing_four_minutes_is_one_stuck_event_at_any_step_length(
    crossroads_env, step_length: float
) -> None:
    """Behind a car stopped for good, the patrol stands until SUMO teleports it (300 s): past
    4 minutes it counts as stuck, once, whatever the step length (steps of 0.1 s do not add
    up to exactly 240 s in floating point)."""
    blocked = _blockers([("n1_1-n2_1", 150.0, 5.0, T0)])
    env = crossroads_env(
        {"step_length": step_length, "routes_xml": blocked}, background_traffic=True
    )
    env.reset(seed=0, options={"date": DATE})
    env.step(2)  # east, onto the blocked block
    _, _, term, trunc, info = env.step(0)
    assert not (term or trunc) and info["elapsed_s"] > 300.0
    assert env.stats["teleports"] == 1 and env.stats["stuck_events"] == 1


def test_two_teleports_count_two_and_the_edges_jumped_are_not_patrolled(crossroads_env) -> None:
    """Cars stopped for good on n1_1-s1 (the block east of the centre, split by a 3-m edge) and
    on n2_1-n2_2: SUMO teleports the patrol past each. The first jump carries it over the
    3-m edge s1-s2 (too short to insert a car on) onto s2-n2_1. s1-s2 was not driven: it
    earns no coverage, keeps its idleness, is not visited and not counted as crossed."""
    short, landed = "s1-s2", "s2-n2_1"
    blocked = _blockers([("n1_1-s1", 90.0, 5.0, T0), ("n2_1-n2_2", 150.0, 5.0, T0)])
    env = crossroads_env(
        {"split_m": 3.0, "time_to_teleport": 20, "routes_xml": blocked,
         "risk": {short: 2.0, landed: 1.0}},
        background_traffic=True,
        reward=_weights(coverage=1.0),
    )  # fmt: skip
    env.reset(seed=0, options={"date": DATE})
    _, _, _, _, info = env.step(2)  # east, onto the first half of the block
    assert info["edge"] == "n1_1-s1" and _edge_names(env, env.exits()) == [short, "s1-n1_1"]
    _, r, term, trunc, info = env.step(0)  # straight on: stuck behind the car, teleported
    assert not (term or trunc) and env.stats["teleports"] == 1
    assert info["edge"] == landed and env.stats["short_edges_crossed"] == 0
    t = info["sim_time"]
    assert r == pytest.approx(1.0 * (t - T0) / 3600.0)  # the edge it landed on, no more
    assert env.idleness_now()[env.road.index[short]] == t - T0  # never patrolled
    assert short not in _edge_names(env, [e for _, e in env.visits])
    _, _, _, _, info = env.step(0)  # left at n2_1: north, onto the second blocked block
    assert info["edge"] == "n2_1-n2_2" and env.stats["teleports"] == 1
    _, _, term, trunc, info = env.step(0)
    assert not (term or trunc) and info["edge"] == "n2_2-n1_2"
    assert env.stats["teleports"] == 2  # the second teleport counts too
    for a in (2, 0):  # and the patrol drives on unblocked
        _, _, term, trunc, info = env.step(a)
        assert not (term or trunc)
    assert env.episode_metrics()["teleports"] == 2 and env.stats["reinsertions"] == 0


def _jammed(tmp_path: Path, *, free: tuple[str, ...] = ()) -> str:
    """Every lane full (but ``free``'s); the start edge fills behind the patrol once it has left."""
    net = sumolib.net.readNet(str(crossroads_net(tmp_path / "net")))
    lengths = {e.getID(): e.getLength() for e in net.getEdges()}
    jams = [(e, n - 0.5, n - 4.0, T0) for e, n in lengths.items() if e not in (WEST_IN, *free)]
    n = lengths[WEST_IN]
    jams.append((WEST_IN, n - 20.0, n - 24.0, T0 + 30))
    return _blockers(jams)


def test_a_patrol_that_cannot_be_reinserted_ends_the_episode(crossroads_env, tmp_path) -> None:
    """Stuck at the centre, the patrol is teleported to its route's end and removed; no edge
    takes it back: each candidate (its edge and the three ahead) is tried for
    ``max_reinsert_wait_s``, then the episode terminates (the patrol is lost)."""
    routes = _jammed(tmp_path)
    elapsed = {}
    for wait_s in (10.0, 60.0):
        env = crossroads_env(
            {"time_to_teleport": 20, "routes_xml": routes},
            background_traffic=True,
            max_reinsert_wait_s=wait_s,
        )
        env.reset(seed=0, options={"date": DATE})
        _, _, term, trunc, info = env.step(2)
        assert term and not trunc
        ep = info["episode"]
        assert ep["teleports"] == 1 and ep["reinsertions"] == 1 and ep["lost"]
        elapsed[wait_s] = info["elapsed_s"]
    assert elapsed[60.0] - elapsed[10.0] == pytest.approx(4 * 50.0, abs=4.0)


def test_a_removed_patrol_is_reinserted_on_the_next_free_edge(crossroads_env, tmp_path) -> None:
    """As above, but the third exit ahead is free: the patrol goes on from there."""
    free = "n1_1-n1_0"
    env = crossroads_env(
        {"time_to_teleport": 20, "routes_xml": _jammed(tmp_path, free=(free,))},
        background_traffic=True,
        max_reinsert_wait_s=10.0,
    )
    env.reset(seed=0, options={"date": DATE})
    _, _, term, trunc, info = env.step(2)
    assert not (term or trunc)
    assert info["edge"] == free  # re-inserted there, and driven to its end: a decision
    assert env.stats["teleports"] == 1 and env.stats["reinsertions"] == 1
    assert "lost" not in env.stats


def test_an_edge_shorter_than_one_step_is_crossed_not_lost_and_counted(crossroads_env) -> None:
    """Two junctions 3 m apart mid-block (like the stub edges of OSM nets): at full speed the
    patrol crosses the 3-m edge within one 1-s step. SUMO removes a vehicle at its route's
    end, so the route must reach beyond it; the edge counts as patrolled (reward, idleness,
    visits) and the junction at its end, never seen, is taken straight ahead."""
    short = "s1-s2"
    env = crossroads_env({"split_m": 3.0, "risk": {short: 2.0}}, reward=_weights(coverage=1.0))
    env.reset(seed=0, options={"date": DATE})
    j = env.road.index[short]
    assert env.road.length[j] < SPEED_MS * 1.0  # shorter than one step's drive
    _, _, _, _, info = env.step(2)  # east, onto the first half of the block
    assert info["edge"] == "n1_1-s1" and _edge_names(env, env.exits()) == [short, "s1-n1_1"]
    _, reward, term, trunc, info = env.step(0)  # straight, onto the short edge
    assert not (term or trunc)
    assert env.stats["reinsertions"] == 0  # not lost
    assert info["edge"] == "s2-n2_1" and env.stats["short_edges_crossed"] == 1
    assert [env.road.ids[e] for _, e in env.visits[-2:]] == [short, "s2-n2_1"]
    t = info["sim_time"]  # booked when the patrol is seen beyond it, within a second
    assert reward == pytest.approx(2.0 * (t - T0) / 3600.0)
    assert env.idleness_now()[j] == 0.0
    _, _, term, trunc, info = env.step(0)  # and it drives on from there as usual
    assert not (term or trunc) and info["edge"] == "n2_1-n2_2"


# ------------------------------------------------------------ observation


def test_reach_gives_each_exit_the_best_unwatched_risk_per_second_beyond_it(
    crossroads_env,
) -> None:
    """One risky edge, n1_2-n2_2, north-east of the centre: coming north into the centre,
    straight on leads onto it at once, the other exits only around a block. The ``reach`` slots
    hold ρ·min(I, I_cap) / (τ_exit + T(exit → target) + t0) in units of the risk scale ×
    I_cap per 10 min, the local features come first unchanged."""
    target = "n1_2-n2_2"
    local = crossroads_env({"risk": {target: 2.0}})
    obs_local, _ = local.reset(seed=0, options={"date": DATE})
    env = crossroads_env({"risk": {target: 2.0}}, obs_mode="reach")
    obs, _ = env.reset(seed=0, options={"date": DATE})
    n_local = obs_local["observation"].size
    assert obs["observation"].size == n_local + env.K
    np.testing.assert_array_equal(obs["observation"][:n_local], obs_local["observation"])
    _, _, _, _, info = env.step(4)  # right: south (idleness is 0 everywhere at the start)
    obs, _, _, _, info = env.step(6)  # U-turn at n1_0: northbound into the centre again
    assert info["edge"] == "n1_0-n1_1"
    assert _edge_names(env, env.exits()) == ["n1_1-n0_1", "n1_1-n1_2", "n1_1-n2_1", "n1_1-n1_0"]
    reach = obs["observation"][n_local:]
    tt = env.travel_times_now()
    j = env.road.index
    idle = env.idleness_now()[j[target]]
    assert idle > 0
    ref = 2.0 * 7200.0 / 600.0
    north = 2.0 * idle / (tt[j["n1_1-n1_2"]] + tt[j[target]] + 10.0) / ref
    assert reach[1] == pytest.approx(north, rel=1e-5)  # straight on, then right onto it
    assert reach[1] > max(reach[0], reach[2], reach[3]) > 0  # the others go round a block
    assert reach[4:].tolist() == [0.0] * (env.K - 4)  # slots without an exit


# ------------------------------------------------------- DST and calendar

DST_WINDOW = {"start": dt.date(2024, 3, 9), "end": dt.date(2024, 11, 2)}


@pytest.mark.parametrize(
    ("date", "hours", "inside", "outside"),
    [
        # spring forward (02:00 EST -> 03:00 EDT on 10 March): 23:00 -> 07:00 is 7 h
        ("2024-03-09", 7, ["2024-03-10 01:59-05:00", "2024-03-10 03:00-04:00",
                           "2024-03-10 06:59-04:00"],
         ["2024-03-09 22:59-05:00", "2024-03-10 07:00-04:00"]),
        # fall back (02:00 EDT -> 01:00 EST on 3 November): 9 h, 01:30 happens twice
        ("2024-11-02", 9, ["2024-11-03 01:30-04:00", "2024-11-03 01:30-05:00",
                           "2024-11-03 06:59-05:00"],
         ["2024-11-02 22:59-04:00", "2024-11-03 07:00-05:00"]),
        ("2024-10-10", 8, ["2024-10-11 01:30-04:00"], ["2024-10-11 07:00-04:00"]),
    ],
)  # fmt: skip
def test_midnight_shift_across_dst_lasts_its_real_hours_and_replays_its_incidents(
    crossroads_env, tmp_path: Path, date: str, hours: int, inside: list, outside: list
) -> None:
    """The patrol dwells at one spot all shift; incidents there are replayed at their real time."""
    net = sumolib.net.readNet(str(crossroads_net(tmp_path / "net")))
    spot = _point(net, WEST_IN, along=0.97)  # where the patrol stops (end of its block)
    times = pd.to_datetime(inside + outside, utc=True)
    pd.DataFrame({"time": times, "lon": spot[0], "lat": spot[1], "severity": 1.0}).to_parquet(
        tmp_path / "inc.parquet"
    )
    env = crossroads_env(
        DST_WINDOW, incidents="replay", incidents_file=str(tmp_path / "inc.parquet"),
        dwell_s=1e6, shift="MIDNIGHT",
    )  # fmt: skip
    _, info = env.reset(seed=0, options={"date": date})
    start = info["sim_time"]
    _, _, term, trunc, info = env.step(2 * env.K)
    assert trunc and not term
    ep = info["episode"]
    assert ep["sim_hours"] == pytest.approx(hours, abs=1 / 3600)
    assert info["sim_time"] == 31 * 3600 + (hours - 8) * 3600  # SUMO s since local midnight
    assert start == 23 * 3600 + 1  # (one second to insert the patrol)
    assert ep["incidents"] == len(inside) and ep["intercepted"] == len(inside)


@pytest.mark.parametrize("date", ["2024-03-09", "2024-11-02"])
def test_risk_of_each_real_hour_across_dst(crossroads_env, date: str) -> None:
    """Every edge's risk is the table's hour number: the env must read the hour it is in."""
    env = crossroads_env(DST_WINDOW | {"by_hour": True}, dwell_s=1700.0, shift="MIDNIGHT")
    first = pd.Timestamp(DST_WINDOW["start"]).tz_localize(TZ)
    midnight = pd.Timestamp(date).tz_localize(TZ)
    _, info = env.reset(seed=0, options={"date": date})
    seen, trunc = [], False
    while not trunc:
        now = midnight + pd.Timedelta(seconds=info["sim_time"])  # absolute time: DST-safe
        hour_number = (now.tz_convert("UTC").floor("h") - first) / pd.Timedelta(hours=1)
        assert env.edge_risk_now()[0] == hour_number, now
        seen.append(now.tz_convert(TZ).hour)
        _, _, _, trunc, info = env.step(2 * env.K)
    assert seen[0] == 23 and seen[-1] == 6
    assert (1 in seen) and (3 in seen)  # the hours around the change were both lived


def _hour_number(midnight: pd.Timestamp, t: float) -> float:
    """The ``by_hour`` table's risk at SUMO second ``t``: the real (UTC) hour's number."""
    now = midnight + pd.Timedelta(seconds=t)  # absolute time: DST-safe
    first = pd.Timestamp(DST_WINDOW["start"]).tz_localize(TZ)
    return (now.tz_convert("UTC").floor("h") - first) / pd.Timedelta(hours=1)


def _watched(midnight: pd.Timestamp, a: float, b: float) -> float:
    """∫ ρ dt / 3600 over [a, b] for the ``by_hour`` table (ρ steps at each real hour)."""
    total, t = 0.0, a
    while t < b:
        nxt = min(b, (np.floor(t / 3600.0) + 1) * 3600.0)  # SUMO hours are real hours
        total += _hour_number(midnight, t) * (nxt - t) / 3600.0
        t = nxt
    return total


@pytest.mark.parametrize("date", ["2024-03-09", "2024-11-02"])
def test_coverage_takes_the_risk_of_the_hour_entered_and_of_each_hour_dwelt(
    crossroads_env, date: str
) -> None:
    """Every edge's risk is the table's hour number, so it changes at each hour. Over the
    first four hours of a night shift across a DST change, the patrol dwells through most of
    each hour; before the end of an even hour it drives blocks across the boundary, across
    the end of an odd hour it stays parked. Each block entered earns ρ of the hour it was
    entered in × its idleness, each dwell ∫ρ over the hours it spans, where that hour is the
    real one, not the wall clock's (01:00–02:00 happens twice on 3 November, 02:00–03:00
    never on 10 March)."""
    dwell_s, horizon_h = 600.0, 4
    env = crossroads_env(
        DST_WINDOW | {"by_hour": True},
        reward=_weights(coverage=1.0, idle_cap_s=1e9),
        dwell_s=dwell_s,
        shift="MIDNIGHT",
    )
    midnight = pd.Timestamp(date).tz_localize(TZ)
    _, info = env.reset(seed=0, options={"date": date})
    t0 = env.t0
    last = dict.fromkeys(env.road.ids, t0) | {info["edge"]: info["sim_time"]}
    rng = np.random.default_rng(0)
    driven, dwelt, parked_since = set(), set(), None
    while info["sim_time"] < t0 + horizon_h * 3600.0:
        hour, phase = divmod(info["sim_time"] - t0, 3600.0)
        drive = (hour % 2 == 0 and phase > 3600.0 - dwell_s - 60.0) or (
            hour % 2 == 1 and phase < 60.0
        )
        _, r, term, trunc, info = env.step(int(rng.integers(0, 2)) if drive else 2 * env.K)
        assert not (term or trunc)
        now = info["sim_time"]
        if drive:
            e, parked_since = info["edge"], None
            expected = _hour_number(midnight, now) * (now - last[e]) / 3600.0
            assert r == pytest.approx(expected, rel=1e-9), (e, now)
            last[e] = now
            driven.add(int((now - t0) // 3600))
        else:
            # a fresh dwell starts when the patrol stops, dwell_s before it ends; a dwell
            # chosen while parked goes on from the decision
            start = parked_since if parked_since is not None else now - dwell_s
            assert now - start == dwell_s
            assert r == pytest.approx(_watched(midnight, start, now), rel=1e-9), (start, now)
            if (start - t0) // 3600 != (now - t0) // 3600:
                dwelt.add(int((now - t0) // 3600))
            last[info["edge"]] = parked_since = now
    # blocks were entered in hours 0-3 (a boundary crossed driving at 1 h and 3 h),
    # dwells spanned the boundary at 2 h (and the one at 4 h)
    assert driven == {0, 1, 2, 3} and 2 in dwelt
