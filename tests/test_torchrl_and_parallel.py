"""The TorchRL-native env and process-parallel envs, on real SUMO."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from delayed_env import DelayedEnvFactory
from testkit import crossroads_scenario
from torchrl.envs.utils import check_env_specs

from patrol_sim.env import PatrolEnv
from patrol_sim.parallel import EnvFactory, ProcessVectorEnv, WorkerError
from patrol_sim.torchrl_env import TorchPatrolEnv


def test_torchrl_specs_and_masked_rollout(synthetic_build: Path) -> None:
    env = TorchPatrolEnv(synthetic_build, background_traffic=False)
    try:
        check_env_specs(env)
        env.set_seed(0)
        torch.manual_seed(0)
        td = env.rollout(25, break_when_any_done=False)
        assert td["action_mask"].dtype == torch.bool
        assert td["action_mask"].shape == (25, env.env.n_actions)
        assert (td["next", "elapsed_s"] > 0).all()
        # the same seeds (env and policy) reproduce the whole rollout; another env seed does not
        rollouts = []
        for seed in (0, 0, 1):
            env.set_seed(seed)
            torch.manual_seed(0)
            rollouts.append(env.rollout(25, break_when_any_done=False))
        same, other = rollouts[1], rollouts[2]
        for key in same.keys(include_nested=True, leaves_only=True):
            assert torch.equal(same[key], td[key]), key
        assert not torch.equal(other["next", "observation"], td["next", "observation"])
    finally:
        env.close()


def _inprocess(scenario: Path, seed: int, actions: list[int]) -> list[tuple[str, float]]:
    env = PatrolEnv(scenario, background_traffic=False)
    try:
        env.reset(seed=seed)
        out = []
        for a in actions:
            _, r, *_rest, info = env.step(a)
            out.append((info["edge"], r))
        return out
    finally:
        env.close()


def test_workers_reproduce_the_in_process_episode(synthetic_build: Path) -> None:
    actions = [0, 2, 0, 0, 2, 1, 0, 0, 2, 0]
    with ProcessVectorEnv(EnvFactory(str(synthetic_build), background_traffic=False), 2) as venv:
        first = venv.reset(seeds=[21, 22])
        assert all("observation" in o for o, _ in first)
        per_worker: list[list[tuple[str, float]]] = [[], []]
        for a in actions:
            for i, (_obs, r, _term, _trunc, info) in enumerate(venv.step(np.array([a, a]))):
                per_worker[i].append((info["edge"], r))
    assert per_worker[0] == _inprocess(synthetic_build, 21, actions)
    assert per_worker[0] != per_worker[1]


# ------------------------------------------- process-parallel envs on the crossroads

FUEL_OBS = (6 + 1) * 4 + 2  # local observation: 7 slots x 4 features, then gamma, phi, fuel


@pytest.fixture
def crossroads_dir(tmp_path: Path) -> Path:
    return crossroads_scenario(tmp_path / "x")


def _factory(folder: Path, **settings) -> EnvFactory:
    return EnvFactory(str(folder), background_traffic=False, incidents="none", **settings)


@pytest.mark.timeout(120)  # a pipe mix-up hangs rather than fails
def test_workers_auto_reset_and_hand_back_the_final_info(crossroads_dir: Path) -> None:
    """A tank that runs dry in seconds: every few steps an episode ends in a worker."""
    with ProcessVectorEnv(_factory(crossroads_dir, tank_l=0.04, refuel_threshold=0.0), 2) as venv:
        venv.reset(seeds=[1, 2])
        ended = 0
        for _ in range(12):
            for obs, _r, term, trunc, info in venv.step([0, 2]):
                if term or trunc:
                    ended += 1
                    final = info["final_info"]
                    assert term and final["ran_dry"] and final["episode"]["ran_dry"]
                    assert obs["observation"][FUEL_OBS] == pytest.approx(1.0)  # a new, full tank
                    assert info["fuel_l"] == pytest.approx(0.04) and info["elapsed_s"] == 0.0
                else:
                    assert "final_info" not in info
        assert ended >= 4


@pytest.mark.timeout(120)  # a pipe mix-up hangs rather than fails
def test_a_dead_worker_is_reported_by_number(crossroads_dir: Path) -> None:
    with ProcessVectorEnv(_factory(crossroads_dir), 2) as venv:
        venv.reset(seeds=[1, 2])
        venv.procs[1].kill()
        venv.procs[1].join(timeout=10)
        with pytest.raises(WorkerError, match=r"worker 1 .*died"):
            venv.step([0, 0])


@pytest.mark.timeout(60)  # a wait that misses the death hangs rather than fails
def test_a_worker_that_dies_mid_step_is_reported_by_number(crossroads_dir: Path) -> None:
    """Killed while the caller waits on its step (not before a send): the same error, at once."""
    slow = DelayedEnvFactory(_factory(crossroads_dir), delay_s=30.0, tag=1)
    with ProcessVectorEnv([_factory(crossroads_dir), slow], 2) as venv:
        venv.reset(seeds=[1, 2])
        killer = threading.Timer(1.0, venv.procs[1].kill)
        start = time.monotonic()
        killer.start()
        try:
            with pytest.raises(WorkerError, match=r"worker 1 \(pid \d+\) died \(exit code -9\)"):
                venv.step([0, 0])
        finally:
            killer.cancel()
        assert 1.0 <= time.monotonic() - start < 15.0  # raised on the death, not after the sleep


@pytest.mark.timeout(120)  # a pipe mix-up hangs rather than fails
def test_step_returns_results_in_worker_order_not_arrival_order(crossroads_dir: Path) -> None:
    """Worker 0 is 0.5 s slower per step, so worker 1's result always arrives first."""
    slow = DelayedEnvFactory(_factory(crossroads_dir), delay_s=0.5, tag=0)
    fast = DelayedEnvFactory(_factory(crossroads_dir), delay_s=0.0, tag=1)
    with ProcessVectorEnv([slow, fast], 2) as venv:
        assert [info["tag"] for _obs, info in venv.reset(seeds=[1, 2])] == [0, 1]
        venv.send(0, 0)
        venv.send(1, 0)
        first = venv.poll()  # the premise: worker 1 answers while worker 0 sleeps
        assert [i for i, _res in first] == [1] and first[0][1][4]["tag"] == 1
        assert [(i, res[4]["tag"]) for i, res in venv.poll(timeout=30)] == [(0, 0)]
        for actions in ([0, 2], [2, 0], [1, 1]):
            results = venv.step(actions)
            assert [info["tag"] for *_rest, info in results] == [0, 1]


@pytest.mark.timeout(120)  # a pipe mix-up hangs rather than fails
def test_send_and_poll_keep_each_workers_order(crossroads_dir: Path) -> None:
    """Workers driven out of step with each other give each its own in-process episode."""
    plans = {0: _random_slots(14, seed=1), 1: _random_slots(9, seed=2)}
    got: dict[int, list] = {0: [], 1: []}
    with ProcessVectorEnv(_factory(crossroads_dir), 2) as venv:
        venv.reset(seeds=[5, 6])
        for i in (0, 1):
            venv.send(i, plans[i][0])
        while any(len(got[i]) < len(plans[i]) for i in (0, 1)):
            ready = venv.poll(timeout=60)
            assert ready, "a worker sent nothing for 60 s"
            for i, (_obs, r, _term, _trunc, info) in ready:
                got[i].append((info["edge"], info["sim_time"], r))
                if len(got[i]) < len(plans[i]):
                    venv.send(i, plans[i][len(got[i])])
    for i, seed in ((0, 5), (1, 6)):
        env = PatrolEnv(crossroads_dir, background_traffic=False, incidents="none")
        try:
            env.reset(seed=seed)
            want = []
            for a in plans[i]:
                _, r, _, _, info = env.step(a)
                want.append((info["edge"], info["sim_time"], r))
        finally:
            env.close()
        assert got[i] == want
    assert got[0][: len(got[1])] != got[1]


def _random_slots(n: int, *, seed: int) -> list[int]:
    return [int(a) for a in np.random.default_rng(seed).integers(0, 4, size=n)]
