"""Non-learning patrol policies on the synthetic city."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.baselines import FixedLoopPolicy, GreedyRiskPolicy, make_policy
from agents.oracle import OraclePlanPolicy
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


def _actions(env: PatrolEnv, policy, *, seed: int, n: int) -> list[int]:
    obs, info = env.reset(seed=seed)
    policy.reset(env)
    actions = []
    while len(actions) < n and "episode" not in info:
        actions.append(policy.act(obs, env))
        obs, _, _, _, info = env.step(actions[-1])
    return actions


def test_oracle_plan_with_one_candidate_drives_the_risk_tour(env: PatrolEnv) -> None:
    """Its candidate 0 is the tour's own target: with no other candidate it is the tour."""
    tour = _actions(env, make_policy("risk-tour"), seed=6, n=300)
    oracle = _actions(env, OraclePlanPolicy(candidates=1), seed=6, n=300)
    assert len(tour) == 300 and oracle == tour


def test_oracle_plan_looks_ahead_and_departs_from_the_tour(env: PatrolEnv) -> None:
    """With candidates to choose from, the look-ahead changes some targets (else it is
    the tour under another name)."""
    pol = OraclePlanPolicy(candidates=4, horizon_s=300.0)
    tour = _actions(env, make_policy("risk-tour"), seed=6, n=150)
    oracle = _actions(env, pol, seed=6, n=150)
    assert oracle != tour


@pytest.mark.slow
def test_oracle_plan_beats_the_risk_tour_on_empty_roads(env: PatrolEnv) -> None:
    """Knowing the shift's risk ahead is worth something: over three shifts the planner
    books more reward and more risk covered than the tour it rolls out."""
    tour = [run_episode(env, make_policy("risk-tour"), seed=s) for s in (21, 22, 23)]
    oracle = [run_episode(env, make_policy("oracle-plan"), seed=s) for s in (21, 22, 23)]
    for key in ("reward", "risk_covered"):
        assert np.mean([m[key] for m in oracle]) > np.mean([m[key] for m in tour])
