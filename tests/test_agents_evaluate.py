"""Paired evaluation, SUMO output, the risk tour, the reward against exploits, gym.make."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from testkit import crossroads_scenario

from agents.baselines import make_policy
from agents.episodes import EpisodeSet
from agents.evaluate import play
from patrol_sim.env import PATROL_ID, PatrolEnv

PATROL = [sys.executable, "-m", "experiments.cli"]


@pytest.fixture(scope="module")
def quiet(synthetic_build: Path):
    env = PatrolEnv(synthetic_build, background_traffic=False)
    yield env
    env.close()


@pytest.fixture(scope="module")
def episodes(synthetic_build: Path) -> EpisodeSet:
    return EpisodeSet.draw(synthetic_build, n=2, seed=3, env={"traffic": "none"})


def test_episode_set_is_drawn_from_held_out_dates_and_saved(
    episodes: EpisodeSet, synthetic_build: Path, tmp_path: Path
) -> None:
    assert {e.date for e in episodes.episodes} <= {f"2024-10-{d}" for d in range(22, 29)}
    again = EpisodeSet.load(episodes.save(tmp_path / "set.json"))
    assert again == episodes
    (tmp_path / "bad.json").write_text('{"scenario": "x"}')
    with pytest.raises(ValueError, match="not an episode set"):
        EpisodeSet.load(tmp_path / "bad.json")


def test_evaluation_is_paired(synthetic_build: Path, tmp_path: Path, quiet: PatrolEnv) -> None:
    """Every policy drives the same shifts: same date, start, SUMO seed and incidents."""
    out = tmp_path / "eval"
    cmd = [*PATROL, "agents", "evaluate", "--policy", "random", "idleness", "--scenario",
           str(synthetic_build), "--episodes", "2", "--seed", "5", "--traffic", "none",
           "--workers", "2", "--out", str(out)]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    with (out / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4
    key = ("date", "seed", "incidents", "shift")
    by_policy = {p: [tuple(r[k] for k in key) for r in rows if r["policy"] == p]
                 for p in ("random", "idleness")}  # fmt: skip
    assert by_policy["random"] == by_policy["idleness"]
    assert len(set(by_policy["random"])) == 2  # two different episodes
    assert (out / "episode_set.json").is_file() and (out / "run.json").is_file()
    # where each patrol spent its shift: its seconds per edge sum to the shift's length
    with (out / "edge_time.csv").open() as fh:
        times = list(csv.DictReader(fh))
    for r in rows:
        spent = [float(t["seconds"]) for t in times
                 if (t["policy"], t["episode"]) == (r["policy"], r["episode"])]  # fmt: skip
        assert sum(spent) == pytest.approx(3600 * float(r["sim_hours"]), abs=1e-3 * len(spent))
        assert min(spent) > 0 and len(spent) > 10
    with (out / "episode_incidents.csv").open() as fh:
        points = list(csv.DictReader(fh))
    for r in rows:  # the incidents the episode replayed, the same for both policies
        mine = [
            (p["x"], p["y"])
            for p in points
            if (p["policy"], p["episode"]) == (r["policy"], r["episode"])
        ]
        assert len(mine) == int(r["incidents"]) > 0
        other = "idleness" if r["policy"] == "random" else "random"
        assert mine == [(p["x"], p["y"]) for p in points
                        if (p["policy"], p["episode"]) == (other, r["episode"])]  # fmt: skip
    # the saved set replays the very same episodes, in this process too
    saved = EpisodeSet.load(out / "episode_set.json")
    assert [r["date"] for r in rows[:2]] == [e.date for e in saved.episodes]  # held-out dates
    env = PatrolEnv(synthetic_build, **saved.env)
    try:
        m = play(env, make_policy("idleness"), saved, 1)
    finally:
        env.close()
    assert m["reward"] == pytest.approx(float(rows[3]["reward"]), rel=1e-12)


def test_evaluate_writes_each_episodes_sumo_output(tmp_path: Path) -> None:
    """--sumo-output: the patrol's whole shift as FCD (the path it drove) and its tripinfo."""
    traffic = '<routes><flow id="bg" begin="0" end="86400" period="120" from="n0_0-n1_0" to="n1_0-n2_0"/></routes>\n'
    folder = crossroads_scenario(tmp_path / "crossroads", routes_xml=traffic)
    out, sumo = tmp_path / "eval", tmp_path / "sumo"
    cmd = [*PATROL, "agents", "evaluate", "--policy", "idleness", "--scenario", str(folder),
           "--episodes", "1", "--holdout-days", "1", "--traffic", "micro",
           "--sumo-output", str(sumo), "--out", str(out)]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    row = json.loads((out / "metrics.json").read_text())[0]
    fcd, trips = sumo / "idleness" / "0.fcd.xml", sumo / "idleness" / "0.tripinfo.xml"
    assert Path(row["fcd_output"]) == fcd.resolve()
    assert Path(row["tripinfo_output"]) == trips.resolve()

    times, xy, ids = [], [], set()
    for step in ET.parse(fcd).getroot().iter("timestep"):  # a complete file: SUMO closed it
        for v in step.iter("vehicle"):
            ids.add(v.get("id"))
            times.append(float(step.get("time")))
            xy.append((float(v.get("x")), float(v.get("y"))))
    assert ids == {PATROL_ID}  # not the background traffic
    assert np.all(np.diff(times) > 0)
    assert times[-1] - times[0] >= row["sim_hours"] * 3600 - 2  # the whole shift
    driven_km = np.hypot(*np.diff(np.asarray(xy), axis=0).T).sum() / 1000
    assert driven_km == pytest.approx(row["km"], rel=0.02) and row["km"] > 10

    (trip,) = ET.parse(trips).getroot().iter("tripinfo")  # unfinished: written at the end
    assert trip.get("id") == PATROL_ID and float(trip.get("depart")) == times[0]
    assert float(trip.get("routeLength")) / 1000 == pytest.approx(row["km"], rel=0.02)


class DwellForever:
    """Exploit: park on the block and watch it all shift."""

    name = "dwell-forever"

    def reset(self, env: PatrolEnv) -> None:
        pass

    def act(self, obs: dict, env: PatrolEnv) -> int:
        return 2 * env.K


class Circle:
    """Exploit: the same turn at every junction, round and round one block."""

    name = "circle"

    def reset(self, env: PatrolEnv) -> None:
        pass

    def act(self, obs: dict, env: PatrolEnv) -> int:
        exits = env.exits()
        return 2 * (len(exits) - 2 if len(exits) > 2 else 0)


class DwellOnHotspot:
    """Exploit: drive to the riskiest block and dwell there for the rest of the shift."""

    name = "dwell-on-hotspot"

    def reset(self, env: PatrolEnv) -> None:
        self.tour = make_policy("risk-tour")
        self.tour.reset(env)
        self.top = int(np.argmax(env.edge_risk_shift_mean()))

    def act(self, obs: dict, env: PatrolEnv) -> int:
        return 2 * env.K if env.current_edge() == self.top else self.tour.act(obs, env)


class ScanAlways:
    """Exploit: an idleness patrol with the scan flag always on."""

    name = "scan-always"

    def reset(self, env: PatrolEnv) -> None:
        self.inner = make_policy("idleness")

    def act(self, obs: dict, env: PatrolEnv) -> int:
        return self.inner.act(obs, env) | 1


def test_reward_cannot_be_gamed_by_circling_dwelling_or_scanning(
    quiet: PatrolEnv, episodes: EpisodeSet
) -> None:
    """Each exploit earns less reward than an honest patrol, as it patrols worse."""
    honest = play(quiet, make_policy("idleness"), episodes, 0)
    for exploit in (DwellForever(), Circle(), DwellOnHotspot()):
        m = play(quiet, exploit, episodes, 0)
        assert m["reward"] < 0.2 * honest["reward"], exploit.name
        assert m["risk_covered"] < 0.2 * honest["risk_covered"], exploit.name
    scan = play(quiet, ScanAlways(), episodes, 0)  # slower driving covers less: less reward
    assert scan["reward"] < honest["reward"] and scan["risk_covered"] < honest["risk_covered"]


def test_risk_tour_beats_the_other_heuristics(quiet: PatrolEnv, episodes: EpisodeSet) -> None:
    rows = {n: play(quiet, make_policy(n, seed=0), episodes, 1)
            for n in ("risk-tour", "idleness", "greedy", "fixed-loop", "random")}  # fmt: skip
    best = rows.pop("risk-tour")
    assert best["invalid_actions"] == 0
    for name, m in rows.items():
        assert best["reward"] > m["reward"], name
        assert best["risk_covered"] > m["risk_covered"], name


def test_gym_make_with_no_arguments(synthetic_build: Path, tmp_path: Path) -> None:
    (tmp_path / "build" / "scenarios").mkdir(parents=True)
    (tmp_path / "build" / "scenarios" / "synthetic").symlink_to(synthetic_build)
    code = (
        "import gymnasium as gym, patrol_sim\n"
        "for name in ('PatrolTestbed/Patrol-v0', 'PatrolTestbed/PatrolPaper-v0'):\n"
        "    env = gym.make(name, background_traffic=False)\n"
        "    obs, info = env.reset(seed=0)\n"
        "    assert env.observation_space.contains(obs), name\n"
        "    env.close()\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"})  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]


@pytest.mark.slow
def test_gym_make_builds_the_default_city_on_first_use(tmp_path: Path) -> None:
    code = "import gymnasium as gym, patrol_sim\nenv = gym.make('PatrolTestbed/Patrol-v0')\nenv.close()\n"
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "build" / "scenarios" / "synthetic" / "scenario.yaml").is_file()
    assert gym.spec("PatrolTestbed/Patrol-v0").entry_point == "patrol_sim.default_scenario:make_env"


def test_a_saved_episode_set_of_another_scenario_is_refused(tmp_path: Path) -> None:
    from agents.episodes import Episode
    from experiments.agent_runs import saved_episode_set as _saved_episode_set

    path = EpisodeSet(
        scenario="seattle-downtown", shift="EVENING",
        episodes=[Episode(seed=1, date="2021-12-25", start_edge="e")], env={"traffic": "none"},
    ).save(tmp_path / "episode_set.json")  # fmt: skip
    with pytest.raises(ValueError, match="episode set of 'seattle-downtown', not 'synthetic'"):
        _saved_episode_set(str(path), tmp_path / "synthetic", None)
    here = _saved_episode_set(str(path), tmp_path / "seattle-downtown", "micro")
    assert here.env["traffic"] == "micro" and here.episodes[0].date == "2021-12-25"


def test_random_policy_walk_depends_on_its_episode_only(
    synthetic_build: Path, quiet: PatrolEnv
) -> None:
    """The random heuristic's row of an episode is the same in a set of 1 or of 3."""
    three = EpisodeSet.draw(synthetic_build, n=3, seed=11, env={"traffic": "none"})
    walker = make_policy("random", seed=4)
    in_three = [play(quiet, walker, three, k) for k in range(3)][2]
    alone = play(quiet, make_policy("random", seed=4), three, 2)
    strip = ("wall_s",)
    assert {k: v for k, v in in_three.items() if k not in strip} == {
        k: v for k, v in alone.items() if k not in strip
    }
    other_seed = play(quiet, make_policy("random", seed=5), three, 2)
    assert other_seed["km"] != alone["km"]  # the policy's seed still picks the walk
