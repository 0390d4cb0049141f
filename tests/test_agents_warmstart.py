"""Warm starts: risk-tour demonstrations in the learner's env, DQfD and behaviour cloning on them."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from tensordict import TensorDict

from agents import demonstrations
from agents.baselines import make_policy
from agents.collect import env_settings
from agents.config import ConfigError, DQNConfig, config_from_dict, load_config
from agents.dqn import make_qnet, margin_loss
from agents.evaluate import LearnedPolicy
from patrol_sim.env import PatrolEnv

PATROL = [sys.executable, "-m", "experiments.cli"]
WARM = ["warm_start.source=risk-tour", "warm_start.shifts=1", "warm_start.pretrain_steps=300"]


def _train(scenario: Path, run_dir: Path, algo: str, *sets: str) -> None:
    """A tiny `patrol agents train` in the targets space on empty roads (by default no RL
    update after the pre-training; ``sets`` come last and override)."""
    no_rl = "buffer.learning_starts=1000" if algo == "ddqn" else "optim.frames_per_batch=1000"
    cmd = [*PATROL, "agents", "train", "--algo", algo, "--scenario", str(scenario),
           "--run-dir", str(run_dir), "--set", "logger.progress=false", "env.traffic=none",
           "env.action_space=targets", "collector.total_frames=40", no_rl, *sets]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]


@pytest.mark.parametrize("space", ["targets", pytest.param("drive", marks=pytest.mark.slow)])
def test_demonstrations_load_with_the_risk_tours_returns(
    synthetic_build: Path, tmp_path: Path, space: str
) -> None:
    """A recorded shift's return is the risk tour's own episode reward on that shift and seed."""
    sets = [f"env.action_space={space}", "env.traffic=none", "warm_start.source=risk-tour",
            "warm_start.shifts=1"]  # fmt: skip
    cfg = load_config("ddqn", overrides=sets)
    cfg.env.scenario = str(synthetic_build)
    demonstrations.record(cfg, tmp_path)
    demos, meta = demonstrations.load(tmp_path)
    (ep,) = meta["episodes"]
    assert len(demos) == ep["decisions"] > 100
    rewards = demos["next", "reward"].double()
    assert float(rewards.sum()) == pytest.approx(ep["return"], rel=1e-6)
    # the tour itself, in the action space it was written for, on the same shift and seed
    env = PatrolEnv(synthetic_build, **{**env_settings(cfg), "action_space": "slots"})
    try:
        obs, info = env.reset(seed=ep["reset_seed"])
        tour = make_policy("risk-tour")
        tour.reset(env)
        while "episode" not in info:
            obs, _, _, _, info = env.step(tour.act(obs, env))
        assert (env.date.isoformat(), env.start_edge) == (ep["date"], ep["start_edge"])
    finally:
        env.close()
    assert info["episode"]["reward"] == pytest.approx(ep["return"], rel=1e-6)
    if space == "targets":
        assert (demos["action"] == 0).all()  # slot 0 is the tour's choice
    # the critic's target: the discounted return-to-go, γ^(Δt/τ) per step, to the shift's end
    g = demos[demonstrations.RETURN_KEY].squeeze(-1).double()
    steps = demos[demonstrations.STEPS_KEY].squeeze(-1).double()
    expected = rewards[:-1].squeeze(-1) + 0.99 ** steps[:-1] * g[1:]
    torch.testing.assert_close(g[:-1], expected, rtol=1e-5, atol=1e-3)  # stored as float32
    assert float(g[-1]) == pytest.approx(float(rewards[-1]))


@pytest.mark.parametrize("algo", ["ddqn", pytest.param("ppo", marks=pytest.mark.slow)])
def test_pretraining_on_risk_tour_demos_picks_slot_0(
    synthetic_build: Path, tmp_path: Path, algo: str
) -> None:
    """DQfD (DDQN) and behaviour cloning (PPO) make the greedy policy the demonstrator's;
    the config round-trips through the run folder and the imitation checkpoint loads on its own."""
    run = tmp_path / f"{algo}-seed0"
    _train(synthetic_build, run, algo, *WARM)
    demos, _ = demonstrations.load(run)
    agent = LearnedPolicy(run / "imitation.pt", act="greedy")
    with torch.no_grad():
        acts = agent.actor(demos.select("observation", "action_mask").clone())["action"]
    assert float((acts == 0).float().mean()) >= 0.98
    assert json.loads((run / "run.json").read_text())["warm_start"] == "risk-tour"
    saved = config_from_dict(yaml.safe_load((run / "config.yaml").read_text()))
    assert asdict(saved.warm_start) == {**asdict(load_config(algo).warm_start), "source": "risk-tour",
                                        "shifts": 1, "pretrain_steps": 300}  # fmt: skip
    assert (run / "policy.pt").is_file()


@pytest.mark.slow
def test_source_none_trains_as_without_a_warm_start(synthetic_build: Path, tmp_path: Path) -> None:
    """``source: none`` records nothing and its weights are those of the same run with the
    warm start at zero strength (no pre-training step, no demonstration in a batch)."""
    sets = ["collector.total_frames=300", "buffer.learning_starts=100"]
    _train(synthetic_build, tmp_path / "none", "ddqn", *sets)
    zero = ["warm_start.source=risk-tour", "warm_start.shifts=1", "warm_start.pretrain_steps=0",
            "warm_start.demo_share=0"]  # fmt: skip
    _train(synthetic_build, tmp_path / "zero", "ddqn", *sets, *zero)
    assert not (tmp_path / "none" / "demonstrations").exists()
    assert not (tmp_path / "none" / "imitation.pt").exists()
    assert json.loads((tmp_path / "none" / "run.json").read_text())["warm_start"] == "none"
    weights = [torch.load(tmp_path / r / "policy.pt", weights_only=True)["model"]
               for r in ("none", "zero")]  # fmt: skip
    assert weights[0].keys() == weights[1].keys()
    for k in weights[0]:
        assert np.array_equal(weights[0][k].numpy(), weights[1][k].numpy()), k


def test_margin_loss_is_dqfds_over_the_valid_actions() -> None:
    """max_a [Q(s, a) + l(a_E, a)] − Q(s, a_E), l = margin off the demonstrator's action,
    the max over valid actions only; zero once a_E leads every valid action by the margin."""
    cfg = load_config("ddqn", overrides=["model.hidden=[]"])
    assert isinstance(cfg, DQNConfig)
    qnet = make_qnet({"obs_dim": 2, "n_actions": 4}, cfg)
    layer = qnet.module[0].module[0]  # the MLP's one linear layer: Q(s, ·) = its bias
    torch.nn.init.zeros_(layer.weight)
    with torch.no_grad():
        layer.bias.copy_(torch.tensor([1.0, 1.5, 0.0, 9.0]))
    batch = TensorDict(
        {"observation": torch.zeros(3, 2), "action": torch.tensor([0, 1, 2]),
         "action_mask": torch.tensor([[True, True, True, False]] * 3)},
        batch_size=[3],
    )  # fmt: skip
    # a_E = 0: max(1, 1.5 + .8, 0 + .8) − 1 = 1.3; a_E = 1: max(1.8, 1.5, .8) − 1.5 = 0.3;
    # a_E = 2: 2.3 − 0 (the masked 9.0 never counts)
    loss = margin_loss(qnet, batch, 0.8).detach()
    assert float(loss) == pytest.approx((1.3 + 0.3 + 2.3) / 3)
    assert float(margin_loss(qnet, batch[1:2], 0.4).detach()) == pytest.approx(0.0)


def test_warm_start_config_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match="warm_start.source"):
        load_config("ppo", overrides=["warm_start.source=oracle"])
    with pytest.raises(ConfigError, match="warm_start.demo_share"):
        load_config("ddqn", overrides=["warm_start.demo_share=1.0"])
