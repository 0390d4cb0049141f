"""One training run and one evaluation, as `patrol agents train|evaluate` run them.

The CLI parses and prints; what a run *is* lives here: the config a run trains
with (the YAML, ``--set`` overrides, then the flags), the config a resumed run
keeps (its own, with the budget extended), the saved or new episode set an
evaluation drives, and the per-episode loop that writes its rows as it goes, so a
stopped evaluation keeps what it did. The sweep (``experiments.sweep``) and the
study's experiments (``experiments.study``) run these same functions, through
the CLI, in subprocesses.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.config import TrainConfig, config_from_dict, load_config, update_to_data
from experiments.runinfo import write_run_info

if TYPE_CHECKING:  # loaded by the functions that use them: a refused `agents train` loads no SUMO
    from agents.episodes import EpisodeSet
from patrol_io.scenario_file import risk_table_paths, scenario_file


def train_config(
    algo: str,
    *,
    path: str | None = None,
    sets: Sequence[str] = (),
    seed: int | None = None,
    shifts: int | None = None,
    workers: int | None = None,
) -> TrainConfig:
    """The config `train` runs with: the YAML, ``--set`` overrides, then the flags (the sweep
    reads it too, for its Ray CPUs and its run.json)."""
    overrides = list(sets)
    for key, value in (("seed", seed), ("collector.total_shifts", shifts),
                       ("collector.workers", workers)):  # fmt: skip
        if value is not None:
            overrides.append(f"{key}={value}")
    return load_config(algo, path=path, overrides=overrides)


def resumed_config(run_dir: Path, algo: str, asked: TrainConfig) -> TrainConfig:
    """A resumed run's own config: the budget may be extended, anything else is the run's."""
    from agents.training import resume_state

    state, _ = resume_state(run_dir, algo)
    saved = config_from_dict(state["config"])
    saved.collector = dataclasses.replace(
        saved.collector,
        total_shifts=asked.collector.total_shifts,
        total_frames=asked.collector.total_frames,
    )
    return saved


def train_run(cfg: TrainConfig, sdir: Path, run_dir: Path, *, resume: bool = False) -> Path:
    """Train ``cfg`` on the scenario folder into ``run_dir`` (or resume it); the ``policy.pt``."""
    from agents.train import check_training_env, train

    if resume:
        cfg = resumed_config(run_dir, cfg.algo, cfg)
    else:
        cfg.env.scenario = str(sdir.resolve())
        if (run_dir / "checkpoints").exists():
            msg = (
                f"{run_dir} already holds a run: pass --resume to continue it or another --run-dir"
            )
            raise ValueError(msg)
    check_training_env(cfg)  # a refused training leaves no run folder behind
    write_run_info(
        run_dir / "resumed" if resume else run_dir, config=dataclasses.asdict(cfg), seed=cfg.seed,
        inputs=scenario_inputs(sdir),
        extra={"obs_mode": cfg.env.obs_mode, "action_space": cfg.env.action_space,
               "update_to_data": update_to_data(cfg), "warm_start": cfg.warm_start.source},
    )  # fmt: skip
    return train(cfg, run_dir, resume=resume)


def evaluate_run(
    policies: list[str],
    episodes: EpisodeSet,
    sdir: Path,
    out: Path,
    *,
    n: int,
    workers: int = 1,
    seed: int = 0,
    act: str = "auto",
    env_overrides: dict[str, Any] | None = None,
    config: dict[str, Any],
    on_row: Callable[[dict[str, Any]], None] = lambda row: None,
) -> Path:
    """Every policy on the episode set into ``out`` (episodes.csv, metrics.json, run.json, and
    edge_time.csv, episode_incidents.csv: ``experiments.patrol_runs``), the rows written after
    every episode; ``config`` is what run.json records."""
    from agents.evaluate import EDGE_SECONDS, INCIDENT_POINTS, evaluate
    from experiments.patrol_runs import (
        EDGE_TIME_FILE,
        EPISODE_INCIDENTS_FILE,
        append_places,
        write_rows,
    )

    out.mkdir(parents=True, exist_ok=True)
    episodes.save(out / "episode_set.json")
    for name in (EDGE_TIME_FILE, EPISODE_INCIDENTS_FILE):  # a rerun starts them over
        (out / name).unlink(missing_ok=True)
    rows = []
    for row in evaluate(policies, episodes, sdir, n=n, workers=workers, seed=seed, act=act,
                        env_overrides=env_overrides):  # fmt: skip
        append_places(row["policy"], row["episode"], row.pop(EDGE_SECONDS),
                      row.pop(INCIDENT_POINTS), out)  # fmt: skip
        rows.append(row)
        write_rows(rows, out)  # after every episode: a stopped evaluation keeps what it did
        on_row(row)
    write_run_info(
        out, config=config, seed=seed,
        inputs=[*scenario_inputs(sdir), out / "episode_set.json", *env_inputs(episodes.env),
                *checkpoint_files(policies)],
    )  # fmt: skip
    return out / "episodes.csv"


def env_inputs(env: dict[str, Any]) -> list[Path]:
    """The files an episode set's env settings read besides the scenario's: the risk tables
    that steer (``risk_dir``) and score (``score_risk_dir``), the incidents replayed."""
    from patrol_io.risk_names import table_path

    found = [table_path(env[k], "edge_risk") for k in ("risk_dir", "score_risk_dir") if env.get(k)]
    return found + ([Path(env["incidents_file"])] if env.get("incidents_file") else [])


def noise_overrides(noise: float | None) -> dict[str, Any]:
    """Env settings for evaluating at ``noise`` × the default telemetry noise (None: as trained).

    ``TelemetryConfig.scaled`` multiplies every channel's noise (GNSS, visual, fuel, speed, and
    the risk features' noise under GNSS loss); 1 is the telemetry every agent trains with."""
    if noise is None:
        return {}
    if noise < 0:
        raise ValueError(f"--noise must be a factor of at least 0, not {noise}")
    from patrol_sim.telemetry import TelemetryConfig

    return {"telemetry": TelemetryConfig().scaled(noise)}


def checkpoint_files(policies: list[str]) -> list[Path]:
    """The checkpoint file each ``[LABEL=]PATH`` policy evaluates (heuristic names have none)."""
    from agents.checkpoint import resolve

    paths = [Path(p.partition("=")[2] or p) for p in policies]
    return [resolve(p) for p in paths if p.exists()]


def saved_episode_set(path: str | Path, sdir: Path, traffic: str | None) -> EpisodeSet:
    """A saved episode set of this scenario, its traffic mode overridden when asked."""
    from agents.episodes import EpisodeSet

    episodes = EpisodeSet.load(path)
    if episodes.scenario != sdir.name:
        raise ValueError(f"{path} is an episode set of {episodes.scenario!r}, not {sdir.name!r}")
    if traffic:
        episodes.env["traffic"] = traffic
    return episodes


def new_episode_set(
    sdir: Path,
    *,
    n: int,
    seed: int,
    shift: str,
    holdout_days: int,
    traffic: str | None = None,
    incidents_file: str | None = None,
) -> EpisodeSet:
    """A new set of held-out episodes, in full traffic unless told (`evaluate` and the sweep)."""
    env: dict[str, Any] = {"traffic": traffic or "micro"}
    if incidents_file:
        env |= {"incidents": "replay", "incidents_file": str(Path(incidents_file))}
    from agents.episodes import EpisodeSet

    return EpisodeSet.draw(sdir, n=n, seed=seed, shift=shift, holdout_days=holdout_days, env=env)


def scenario_inputs(sdir: Path) -> list[Path]:
    """What a run reads of the scenario: its scenario.yaml and risk tables (hashed)."""
    return [scenario_file(sdir), *risk_table_paths(sdir).values()]
