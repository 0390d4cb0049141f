"""``train(cfg, run_dir)``: the learner an algorithm's config names."""

from __future__ import annotations

from pathlib import Path

from agents.config import ActorCriticConfig, DQNConfig, TrainConfig


def check_training_env(cfg: TrainConfig) -> None:
    """Refuse an incomplete scenario (no risk tables, say) and a missing or stale traffic
    recording (or one without the config's shift) here, with the env's own message and the
    command that fixes it, rather than as a dead worker process. Reads the scenario.yaml and
    the recording only: opening a whole env for this cost 11-16 s per run on
    seattle-downtown, which every worker then spent again."""
    from patrol_sim.scenario import load_scenario

    scenario = load_scenario(cfg.env.scenario)
    if cfg.env.traffic != "replay":
        return
    from patrol_sim.traffic import check_shift, read_recording

    meta, _ = read_recording(scenario)
    check_shift(meta, cfg.env.shift)


def train(cfg: TrainConfig, run_dir: str | Path, *, resume: bool = False) -> Path:
    """Train ``cfg.algo`` into ``run_dir``; returns the final ``policy.pt``."""
    check_training_env(cfg)
    if isinstance(cfg, DQNConfig):
        from agents import dqn

        return dqn.train(cfg, run_dir, resume=resume)
    assert isinstance(cfg, ActorCriticConfig)
    from agents import actor_critic

    return actor_critic.train(cfg, run_dir, resume=resume)
