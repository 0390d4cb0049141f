"""``train(cfg, run_dir)``: the learner an algorithm's config names."""

from __future__ import annotations

from pathlib import Path

from agents.config import ActorCriticConfig, DQNConfig, TrainConfig


def check_training_env(cfg: TrainConfig) -> None:
    """Open the training env once in this process, so that a missing or stale traffic
    recording (or one without the config's shift) fails with the env's own message and
    the command that records it, rather than as a dead worker process."""
    from agents.collect import env_settings
    from patrol_sim.env import PatrolEnv

    env = PatrolEnv(cfg.env.scenario, **env_settings(cfg))
    try:
        if cfg.env.traffic == "replay":
            env.reset(seed=cfg.seed)  # reads the shift's recorded speeds
    finally:
        env.close()


def train(cfg: TrainConfig, run_dir: str | Path, *, resume: bool = False) -> Path:
    """Train ``cfg.algo`` into ``run_dir``; returns the final ``policy.pt``."""
    check_training_env(cfg)
    if isinstance(cfg, DQNConfig):
        from agents import dqn

        return dqn.train(cfg, run_dir, resume=resume)
    assert isinstance(cfg, ActorCriticConfig)
    from agents import actor_critic

    return actor_critic.train(cfg, run_dir, resume=resume)
