"""What training's speed rests on: the update-to-data ratio, batched buffer writes, the bench's ratio."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from agents.collect import stack_transitions, transition
from agents.config import ConfigError, DQNConfig, config_from_dict, load_config, update_to_data
from agents.dqn import updates_due
from experiments.bench._common import BenchResult
from experiments.bench.train_bench import add_train_vs_env


def test_train_vs_env_is_the_median_of_the_per_seed_ratios(tmp_path) -> None:
    """Seed k's training is divided by seed k's random run (the same dates and traffic),
    not the median by the median: here they differ (1.0 against 2900/3000)."""
    res = BenchResult("train")
    train = [1000.0, 3000.0, 2900.0]
    random = [4000.0, 3000.0, 2000.0]
    ratios = add_train_vs_env(res, "train_vs_env_replay", train, random, target=">= 0.5")
    assert ratios == [0.25, 1.0, 1.45]
    written = json.loads(res.write(tmp_path).read_text())["metrics"]["train_vs_env_replay"]
    assert written["value"] == 1.0 and written["met"] is True
    assert written["repeats"] == [0.25, 1.0, 1.45] and written["spread"] == [0.25, 1.45]
    assert written["target"] == ">= 0.5" and written["unit"] == "ratio"
    add_train_vs_env(res, "slow", [100.0, 200.0, 300.0], random, target=">= 0.5")
    assert res.metrics["slow"]["met"] is False  # 0.025, 0.067, 0.15
    with pytest.raises(ValueError, match="2 training repeats against 3 random"):
        add_train_vs_env(res, "unpaired", [1.0, 2.0], random)


def test_utd_sets_the_update_schedule_and_old_configs_read_as_their_utd() -> None:
    cfg = load_config("ddqn", overrides=["buffer.learning_starts=30"])
    assert isinstance(cfg, DQNConfig)
    assert cfg.optim.utd == 0.25 and update_to_data(cfg) == 0.25  # the study's: one per 4
    due = [updates_due(cfg, f) for f in range(0, 50)]
    assert due == [0 if f < 30 else (f - 30) // 4 + 1 for f in range(50)]  # as train_every 4
    cfg.optim.utd = 2.0
    assert [updates_due(cfg, f) for f in (29, 30, 31, 32)] == [0, 1, 3, 5]
    cfg.optim.utd = 1 / 3
    assert [updates_due(cfg, f) for f in (30, 32, 33, 60)] == [1, 1, 2, 11]
    cfg.optim.utd = 0.29  # 100 × 0.29 is 28.999999999999996 in floats: 29 updates owed, not 28
    assert updates_due(cfg, 130) == 30
    saved = {"algo": "ddqn", "optim": {"lr": 1e-3, "train_every": 8}}
    assert config_from_dict(saved).optim.utd == 0.125  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="optim.utd must be > 0"):
        load_config("ddqn", overrides=["optim.utd=0"])
    ppo = load_config("ppo", overrides=["optim.frames_per_batch=64", "optim.minibatch_size=32"])
    assert update_to_data(ppo) == 10 * 2 / 64  # epochs × minibatches ÷ decisions


def test_a_batch_of_transitions_is_what_one_add_per_transition_stored() -> None:
    """The replay buffer after one ``extend`` of a stacked batch holds, key for key and
    dtype for dtype, what adding the transitions one by one (as TensorDicts) held."""
    rng = np.random.default_rng(0)
    rows = []
    for k in range(6):
        obs = {"observation": rng.random(5).astype(np.float32), "action_mask": rng.random(4) > 0.3}
        td = TensorDict(
            {"observation": torch.as_tensor(obs["observation"]),
             "action_mask": torch.as_tensor(obs["action_mask"]), "action": torch.tensor(k % 4),
             "action_value": torch.rand(4)}, batch_size=[],
        )  # fmt: skip
        end = k == 5
        info = {"final_info": {"elapsed_s": 300.0, "final_obs": obs}} if end else {"elapsed_s": k}
        rows.append(transition(td, obs, float(k), end, False, info, tau_s=60.0))
    one_by_one = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    for r in rows:
        one_by_one.add(TensorDict(r, batch_size=[]))
    batched = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    batched.extend(stack_transitions(rows))
    a, b = one_by_one[:6], batched[:6]
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert a[key].dtype == b[key].dtype and torch.equal(a[key], b[key]), key
    layout = {k: (b[k].dtype, tuple(b[k].shape[1:])) for k in b.keys(True, True) if k != "index"}
    assert layout == {  # what DQNLoss and GAE read, as the per-transition TensorDicts had it
        "observation": (torch.float32, (5,)), "action_mask": (torch.bool, (4,)),
        "action": (torch.int64, ()), "action_value": (torch.float32, (4,)),
        ("next", "observation"): (torch.float32, (5,)), ("next", "action_mask"): (torch.bool, (4,)),
        ("next", "reward"): (torch.float32, (1,)), ("next", "done"): (torch.bool, (1,)),
        ("next", "terminated"): (torch.bool, (1,)), ("next", "truncated"): (torch.bool, (1,)),
        ("next", "elapsed_s"): (torch.float32, (1,)), "steps_to_next_obs": (torch.float32, (1,)),
    }  # fmt: skip
    assert b["next", "reward"].flatten().tolist() == [0, 1, 2, 3, 4, 5]
    assert b["steps_to_next_obs"][-1].item() == 5.0 and bool(b["next", "done"][-1])
