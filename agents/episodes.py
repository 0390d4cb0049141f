"""Which shifts an agent trains on and which it is judged on.

- The scenario's date window is split once: the last ``holdout_days`` dates are
  for evaluation only, the rest for training (:func:`split_dates`).
- Training episodes are seeded from a schedule (run seed, worker, episode
  number), so a resumed run replays the very episodes an uninterrupted one
  would have (:class:`ScheduledEpisodes`).
- Evaluation episodes are one saved list of (seed, date, start edge)
  (:class:`EpisodeSet`): every policy, heuristic or checkpoint, drives exactly
  these shifts, so every comparison is paired.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from patrol_sim.scenario import load_scenario


def split_dates(scenario: str | Path, holdout_days: int) -> tuple[list[str], list[str]]:
    """(training dates, held-out dates) of the scenario's window; held-out = the last days."""
    dates = [d.isoformat() for d in load_scenario(scenario).dates()]
    if not 0 < holdout_days < len(dates):
        msg = (
            f"{scenario}: holdout_days={holdout_days} must leave training dates in a "
            f"window of {len(dates)} days ({dates[0]} .. {dates[-1]})"
        )
        raise ValueError(msg)
    return dates[:-holdout_days], dates[-holdout_days:]


def episode_seed(run_seed: int, worker: int, episode: int) -> int:
    """A stable 31-bit seed per (run, worker, episode), independent of timing."""
    key = f"{run_seed}/{worker}/{episode}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "little") & 0x7FFFFFFF


class ScheduledEpisodes(gym.Wrapper):
    """Seeds every reset from the schedule and keeps the last observation of an episode.

    ``ProcessVectorEnv`` resets a finished episode at once, so the observation
    that ends it would be lost; it is put into ``info["final_obs"]`` here, for
    bootstrapping a truncated shift.
    """

    def __init__(self, env: gym.Env, *, run_seed: int, worker: int, first_episode: int) -> None:
        super().__init__(env)
        self.run_seed, self.worker, self.episode = run_seed, worker, first_episode - 1

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        self.episode += 1
        if seed is None:
            seed = episode_seed(self.run_seed, self.worker, self.episode)
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, {**info, "episode_index": self.episode}

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            info = {**info, "final_obs": obs}
        return obs, reward, terminated, truncated, info


@dataclass
class TrainingEnvFactory:
    """Picklable recipe for one training worker's env (spawned processes rebuild it)."""

    scenario: str
    settings: dict[str, Any]
    run_seed: int
    worker: int
    first_episode: int = 0

    def __call__(self) -> gym.Env:
        from patrol_sim.env import PatrolEnv

        env = PatrolEnv(self.scenario, **self.settings)
        return ScheduledEpisodes(
            env, run_seed=self.run_seed, worker=self.worker, first_episode=self.first_episode
        )


@dataclass
class Episode:
    seed: int
    date: str
    start_edge: str


@dataclass
class EpisodeSet:
    """The saved evaluation episodes: every policy drives these same shifts."""

    scenario: str
    shift: str
    episodes: list[Episode]
    env: dict[str, Any] = field(default_factory=dict)
    """env settings every evaluation uses (traffic, incidents)"""

    @classmethod
    def draw(
        cls,
        scenario: str | Path,
        *,
        n: int,
        seed: int,
        shift: str = "EVENING",
        holdout_days: int = 7,
        env: dict[str, Any] | None = None,
    ) -> EpisodeSet:
        """``n`` episodes on the held-out dates: dates cycled in order, start edges drawn."""
        sc = load_scenario(scenario)
        _, dates = split_dates(scenario, holdout_days)
        rng = np.random.default_rng(seed)
        starts = sc.patrol.start_edges
        episodes = [
            Episode(
                seed=int(rng.integers(0, 2**31 - 1)),
                date=dates[k % len(dates)],
                start_edge=starts[int(rng.integers(len(starts)))],
            )
            for k in range(n)
        ]
        return cls(scenario=sc.name, shift=shift, episodes=episodes, env=dict(env or {}))

    def options(self, k: int) -> dict[str, Any]:
        e = self.episodes[k]
        return {"date": e.date, "start_edge": e.start_edge, "shift": self.shift}

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(asdict(self), indent=1))
        return path

    @classmethod
    def load(cls, path: str | Path) -> EpisodeSet:
        try:
            raw = json.loads(Path(path).read_text())
            episodes = [Episode(**e) for e in raw.pop("episodes")]
            env = dict(raw.pop("env", {}))
            if "background_traffic" in env:  # a set saved before EnvConfig.traffic
                env.setdefault("traffic", "micro" if env.pop("background_traffic") else "none")
            out = cls(episodes=episodes, env=env, **raw)
            for e in episodes:
                dt.date.fromisoformat(e.date)
        except (OSError, ValueError, TypeError, KeyError) as exc:
            msg = f"{path}: not an episode set written by `patrol agents evaluate` ({exc})"
            raise ValueError(msg) from exc
        return out
