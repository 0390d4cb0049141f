"""The action spaces (patrol_sim/actions): masks, the drive ablation, the targets macro-action."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.baselines import make_policy
from patrol_sim.actions.targets import N_TARGET_FEATURES
from patrol_sim.env import Mode, PatrolEnv

RISKY = {"n1_1-n2_1", "n1_1-n0_1"}  # two blocks of the crossroads carry risk, no other

QUARTER_HOUR_S = 900.0


def _valid_count(env: PatrolEnv) -> int:
    """How many actions the space's own rule says are valid now (the mask's reference)."""
    n_exits = len(env.exits())
    kind = env.cfg.action_space
    if kind == "slots":
        return 2 * n_exits + 2
    if kind == "drive":
        return n_exits
    # targets: the edges with unwatched risk reachable from here (score > 0), at most K
    reach, todo = set(), [env.current_edge()]
    while todo:
        for k in env.road.succ[todo.pop()]:
            if k not in reach:
                reach.add(k)
                todo.append(k)
    reach.discard(env.current_edge())
    value = env.edge_risk_now() * np.minimum(env.idleness_now(), 7200.0)
    worth = sum(value[e] > 0 for e in reach)
    return max(min(worth, env.K), 1)


@pytest.mark.parametrize("kind", ["slots", "drive", "targets"])
def test_masks_mark_the_valid_actions_and_invalid_ones_are_mapped(
    synthetic_build: Path, kind: str
) -> None:
    env = PatrolEnv(synthetic_build, traffic="none", incidents="none", action_space=kind)
    try:
        sizes = {"slots": 2 * (env.K + 1), "drive": env.K, "targets": env.K}
        assert env.action_space.n == sizes[kind]
        obs, _ = env.reset(seed=2)
        rng = np.random.default_rng(0)
        for i in range(24):
            mask = obs["action_mask"].astype(bool)
            assert obs["observation"].shape == env.observation_space["observation"].shape
            assert mask.shape == (env.action_space.n,) and mask.sum() == _valid_count(env)
            if i % 4 == 3 and not mask.all():  # an action outside the mask: mapped, counted
                a = int(rng.choice(np.flatnonzero(~mask)))
                before = env.stats["invalid_actions"]
                obs, _, term, trunc, info = env.step(a)
                assert info["invalid_action"] and env.stats["invalid_actions"] == before + 1
                assert mask[info["mapped_action"]]
            else:
                a = int(rng.choice(np.flatnonzero(mask)))
                obs, _, term, trunc, info = env.step(a)
                assert not info["invalid_action"] and info["mapped_action"] == a
            if term or trunc:
                break
    finally:
        env.close()


def test_drive_never_scans_or_dwells(synthetic_build: Path) -> None:
    env = PatrolEnv(synthetic_build, traffic="none", incidents="none", action_space="drive")
    try:
        obs, _ = env.reset(seed=5)
        rng = np.random.default_rng(1)
        while env.t - env.t0 < QUARTER_HOUR_S:
            # any integer, the dwell and scan actions of `slots` included: none scans or dwells
            n_exits = len(env.exits())
            obs, _, term, trunc, info = env.step(int(rng.integers(-2, 2 * (env.K + 1))))
            assert not env.scan and env.mode not in (Mode.DWELL_TRIP, Mode.DWELLING)
            assert 0 <= info["mapped_action"] < n_exits
            assert env.vehicle.conn.vehicle.getMaxSpeed("patrol_0") == env.vehicle.vmax
            assert not (term or trunc)
        assert env.stats["scans"] == 0 and env.stats["dwells"] == 0
        assert env.stats["invalid_actions"] > 0  # the out-of-range ones were mapped
    finally:
        env.close()


def _drive(env: PatrolEnv, policy, *, seed: int) -> tuple[list[tuple[float, int]], dict]:
    """A quarter of an hour of the shift under ``policy`` (None: slot 0 always)."""
    obs, _ = env.reset(seed=seed)
    if policy is not None:
        policy.reset(env)
    while env.t - env.t0 < QUARTER_HOUR_S:
        obs, _, term, trunc, _ = env.step(0 if policy is None else policy.act(obs, env))
        assert not (term or trunc)
    return list(env.visits), dict(env.stats)


def test_targets_slot_0_drives_the_risk_tour(synthetic_build: Path) -> None:
    """Slot 0 always: the same edges at the same times as the risk tour, fewer decisions."""
    settings = {"traffic": "none", "incidents": "none"}
    env = PatrolEnv(synthetic_build, **settings)
    try:
        visits_tour, stats_tour = _drive(env, make_policy("risk-tour"), seed=7)
    finally:
        env.close()
    env = PatrolEnv(synthetic_build, action_space="targets", **settings)
    try:
        visits, stats = _drive(env, None, seed=7)
    finally:
        env.close()
    t_end = min(visits_tour[-1][0], visits[-1][0])
    n = sum(t <= t_end for t, _ in visits)
    assert n > 50 and visits[:n] == visits_tour[:n]
    assert stats["decisions"] < stats_tour["decisions"]  # one per target, not per junction
    assert stats["invalid_actions"] == stats_tour["invalid_actions"] == 0


def test_targets_mask_only_the_edges_worth_driving_to(crossroads_env) -> None:
    """Fewer targets than slots: the mask has one per risky edge away from the patrol,
    and a slot beyond them is mapped to the last target and counted."""
    env = crossroads_env({"risk": dict.fromkeys(RISKY, 3.6)}, action_space="targets")
    obs, _ = env.reset(seed=0, options={"date": "2024-10-01"})
    for _ in range(8):
        mask = obs["action_mask"].astype(bool)
        n = len(RISKY - {env.road.ids[env.current_edge()]})
        assert mask.tolist() == [True] * n + [False] * (env.K - n)
        before = env.stats["invalid_actions"]
        obs, _, term, trunc, info = env.step(env.K - 1)
        assert info["invalid_action"] and info["mapped_action"] == n - 1
        assert env.stats["invalid_actions"] == before + 1
        assert env.road.ids[env.current_edge()] in RISKY  # it drove to a target
        assert not (term or trunc)


def _target_features(env: PatrolEnv, steps: int) -> np.ndarray:
    """[decision, slot, feature] of ``steps`` decisions driving slot 0 from a fixed start."""
    obs, _ = env.reset(seed=3, options={"date": "2024-10-01"})
    seen = []
    for _ in range(steps):
        seen.append(obs["observation"][-N_TARGET_FEATURES * env.K :].reshape(env.K, -1))
        obs, *_ = env.step(0)
    return np.array(seen)


def test_targets_decision_scale_is_the_network_scale_over_the_decisions_best(
    synthetic_build: Path,
) -> None:
    """`target_scale: decision` (scale-free, for transfer): the same states give each target's
    risk and score over the decision's largest — slot 0's score is 1 — and the same drive."""
    got = {}
    for scale in ("network", "decision"):
        env = PatrolEnv(synthetic_build, action_space="targets", traffic="none",
                        incidents="none", target_scale=scale)  # fmt: skip
        try:
            got[scale] = _target_features(env, 12)
        finally:
            env.close()
    net, dec = got["network"], got["decision"]
    assert not np.allclose(net[:, 0, 3], 1.0)  # on the network's scale, slot 0 is not 1
    np.testing.assert_array_equal(dec[:, :, [0, 2]], net[:, :, [0, 2]])
    for f in (1, 3):
        best = net[:, :, f].max(axis=1, keepdims=True)
        np.testing.assert_allclose(dec[:, :, f], net[:, :, f] / best, rtol=1e-5)
    assert np.all(dec[:, 0, 3] == 1.0) and dec[:, :, [1, 3]].max() <= 1.0
