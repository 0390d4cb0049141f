"""``train(cfg, run_dir)``: the learner an algorithm's config names."""

from __future__ import annotations

from pathlib import Path

from agents.config import ActorCriticConfig, DQNConfig, TrainConfig


def train(cfg: TrainConfig, run_dir: str | Path, *, resume: bool = False) -> Path:
    """Train ``cfg.algo`` into ``run_dir``; returns the final ``policy.pt``."""
    if isinstance(cfg, DQNConfig):
        from agents import dqn

        return dqn.train(cfg, run_dir, resume=resume)
    assert isinstance(cfg, ActorCriticConfig)
    from agents import actor_critic

    return actor_critic.train(cfg, run_dir, resume=resume)
