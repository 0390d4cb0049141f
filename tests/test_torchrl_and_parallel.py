"""The TorchRL-native env and process-parallel envs, on real SUMO."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torchrl.envs.utils import check_env_specs

from patrol_sim.env import PatrolEnv
from patrol_sim.parallel import EnvFactory, ProcessVectorEnv
from patrol_sim.torchrl_env import TorchPatrolEnv


def test_torchrl_specs_and_masked_rollout(synthetic_build: Path) -> None:
    env = TorchPatrolEnv(synthetic_build, background_traffic=False)
    try:
        check_env_specs(env)
        env.set_seed(0)
        td = env.rollout(25)
        assert td["action_mask"].dtype == torch.bool
        assert td["action_mask"].shape == (25, env.env.n_actions)
        assert (td["next", "elapsed_s"] > 0).all()
        # the same seed reproduces the rollout's observations
        env.set_seed(0)
        td2 = env.reset()
        assert torch.equal(td2["observation"], td["observation"][0])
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
