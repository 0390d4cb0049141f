"""Non-learning patrol policies on the synthetic city."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.baselines import FixedLoopPolicy, GreedyRiskPolicy, make_policy
from experiments.patrol_runs import run_episode
from patrol_sim.env import PatrolEnv


@pytest.fixture(scope="module")
def env(synthetic_build: Path):
    e = PatrolEnv(synthetic_build, background_traffic=False)
    yield e
    e.close()


@pytest.mark.parametrize("name", ["random", "greedy", "idleness", "fixed-loop"])
def test_policy_runs_a_whole_shift_without_invalid_actions(env: PatrolEnv, name: str) -> None:
    m = run_episode(env, make_policy(name, seed=1), seed=11)
    assert m["sim_hours"] == pytest.approx(8.0, abs=0.01)
    assert m["invalid_actions"] == 0 and not m["ran_dry"]
    assert m["km"] > 10


def test_greedy_takes_the_riskiest_exit(env: PatrolEnv) -> None:
    obs, _ = env.reset(seed=3)
    pol = GreedyRiskPolicy()
    for _ in range(20):
        a = pol.act(obs, env)
        risk = env.edge_risk_now()
        exits = env.exits()
        chosen = exits[a // 2]
        ahead = [
            risk[j] + 0.5 * (risk[env.road.succ[j]].max() if env.road.succ[j] else 0) for j in exits
        ]
        assert ahead[exits.index(chosen)] == pytest.approx(max(ahead))
        obs, *_ = env.step(a)


def test_fixed_loop_repeats_its_tour_through_the_hotspots(env: PatrolEnv) -> None:
    pol = FixedLoopPolicy(n_hotspots=8)
    run_episode(env, pol, seed=4)
    top = set(np.argsort(-env.edge_risk_shift_mean(), kind="stable")[:8].tolist())
    assert top <= set(pol.loop)
    visits = [e for _, e in env.visits]
    # after joining the loop the patrol drives it over and over: each hotspot many times
    counts = {e: visits.count(e) for e in top}
    assert min(counts.values()) >= 5


def test_idleness_beats_random_on_hotspot_idleness(env: PatrolEnv) -> None:
    idle = run_episode(env, make_policy("idleness"), seed=5)
    rand = run_episode(env, make_policy("random", seed=5), seed=5)
    assert idle["idleness_top_avg_min"] < rand["idleness_top_avg_min"]
