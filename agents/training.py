"""What every learner's training loop shares: the probe env, budgets, RNG states, checkpoints.

The learners (``agents.dqn``, ``agents.actor_critic``) read top to bottom like
CleanRL's scripts; this module holds the plumbing they would otherwise repeat.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from agents import checkpoint
from agents.collect import env_settings
from agents.config import TrainConfig
from agents.runlog import RunLog


def probe_layout(cfg: TrainConfig) -> dict[str, Any]:
    """Observation and action layout of the training env (no SUMO started)."""
    from patrol_sim.env import PatrolEnv

    env = PatrolEnv(cfg.env.scenario, **env_settings(cfg))
    try:
        return checkpoint.env_layout(env)
    finally:
        env.close()


def seed_everything(seed: int) -> None:
    """The learner draws from torch's RNG only (exploration, minibatches, init)."""
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # the workers need the other cores; updates are small


def rng_state() -> dict[str, Any]:
    return {"torch": torch.get_rng_state()}


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])


@dataclass
class Progress:
    """Step counters a checkpoint carries (and a resumed run starts from)."""

    frames: int = 0
    updates: int = 0
    episodes: int = 0
    next_episode: list[int] = field(default_factory=list)
    """per worker: the episode number it starts at when the run resumes"""

    def done(self, cfg: TrainConfig) -> bool:
        c = cfg.collector
        if c.total_frames is not None:
            return self.frames >= c.total_frames
        return self.episodes >= c.total_shifts


def open_log(cfg: TrainConfig, run_dir: Path, prog: Progress, *, resumed: bool) -> RunLog:
    by_frames = cfg.collector.total_frames is not None
    return RunLog(
        run_dir,
        total=cfg.collector.total_frames if by_frames else cfg.collector.total_shifts,  # type: ignore[arg-type]
        unit="decisions" if by_frames else "shifts",
        done=prog.frames if by_frames else prog.episodes,
        resume_at=asdict(prog) if resumed else None,
        tensorboard=cfg.logger.tensorboard,
        progress=cfg.logger.progress,
    )


def tick(log: RunLog, cfg: TrainConfig, prog: Progress, *, episode_ended: bool) -> None:
    """Advance the progress bar by a decision (frame budget) or a shift (shift budget)."""
    if cfg.collector.total_frames is not None or episode_ended:
        log.progress(1, prog.frames)


def episode_row(metrics: dict[str, Any], *, worker: int, prog: Progress) -> dict[str, Any]:
    return {**metrics, "episode": prog.episodes, "worker": worker, "frames": prog.frames,
            "updates": prog.updates}  # fmt: skip


def resume_state(run_dir: Path, algo: str) -> tuple[dict[str, Any], Path]:
    """The latest checkpoint of ``run_dir``, checked to be of ``algo``."""
    folder = checkpoint.latest_checkpoint(run_dir)
    if folder is None:
        raise checkpoint.CheckpointError(f"{run_dir}: nothing to resume (no complete checkpoint)")
    state = checkpoint.load(folder / "state.pt")
    if state["algo"] != algo:
        msg = f"{folder} is a {state['algo']!r} checkpoint, not {algo!r}"
        raise checkpoint.CheckpointError(msg)
    return state, folder


def next_episodes(episode_index: list[int], finished_worker: int) -> list[int]:
    """Where each worker restarts: the one that just reset at its new episode, the others after."""
    return [e if i == finished_worker else e + 1 for i, e in enumerate(episode_index)]


def base_state(cfg: TrainConfig, layout: dict[str, Any], prog: Progress) -> dict[str, Any]:
    return {"algo": cfg.algo, "config": asdict(cfg), "layout": layout, "progress": asdict(prog)}


@dataclass
class Throughput:
    """This leg of a run: wall time from the first decision on, the learner's part, sim time."""

    t0: float = field(default_factory=time.perf_counter)
    learn_s: float = 0.0
    sim_s: float = 0.0

    @contextmanager
    def learning(self) -> Iterator[None]:
        t = time.perf_counter()
        yield
        self.learn_s += time.perf_counter() - t

    def write(self, run_dir: Path, prog: Progress, *, frames_at_start: int) -> Path:
        """``summary.json``: the budget spent and how fast (what the train bench reads)."""
        wall = time.perf_counter() - self.t0
        frames = prog.frames - frames_at_start
        out = {
            "frames": prog.frames, "updates": prog.updates, "shifts": prog.episodes,
            "leg_frames": frames, "leg_wall_s": wall, "leg_sim_hours": self.sim_s / 3600,
            "frames_per_s": frames / wall, "sim_hours_per_wall_hour": self.sim_s / wall,
            "learner_share": self.learn_s / wall,
        }  # fmt: skip
        path = run_dir / "summary.json"
        path.write_text(json.dumps(out, indent=1))
        return path
