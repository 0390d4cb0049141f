"""One evaluated shift per city of an experiment, replayed for its maps (``experiments.study_files``).

The units evaluate in subprocesses and keep only metrics; the KDE-with-path figure,
the interactive maps and the zone × hour heatmap need what only an env knows. So,
once the units are done, :func:`record_shifts` replays episode 0 of each city's
saved episode set (its evaluation traffic) in this process, with the table's best
learner (by mean reward over the evaluation shifts; none where no learner ran)
and the risk tour, through ``agents.evaluate.play``, and writes edges.csv,
paths.csv, incidents.csv (``experiments.episode_record``) and zone_hours.csv.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments import study_files as sf
from experiments.sweep_run import PreparedSweep

RECORDED = (sf.EDGES_FILE, sf.PATHS_FILE, sf.INCIDENTS_FILE, sf.ZONE_HOURS_FILE)
REFERENCE_HEURISTIC = "risk-tour"
EPISODE = 0  # the episode of the saved set that is replayed


def best_learner(episodes: list[dict[str, Any]], scenario: str,
                 algos: Sequence[str]) -> tuple[str, int] | None:  # fmt: skip
    """(algo, run seed) of the highest mean reward on its own city at the default
    telemetry; None where no learner was evaluated there."""
    totals: dict[tuple[str, int], list[float]] = {}
    for r in episodes:
        native = r["trained_on"] == r["scenario"] == scenario and float(r["noise"]) == 1.0
        if native and r["algo"] in algos and r["run_seed"] != "":
            totals.setdefault((r["algo"], int(r["run_seed"])), []).append(float(r["reward"]))
    if not totals:
        return None
    return max(totals, key=lambda k: (sum(totals[k]) / len(totals[k]), k))


def record_city(folder: Path, sweep: PreparedSweep, traffic: str,
                learner: tuple[str, int] | None) -> list[str]:  # fmt: skip
    """Replay episode 0 of the sweep's set with ``learner`` and the risk tour; who was drawn."""
    from agents.evaluate import LearnedPolicy, env_for, env_settings, load_policy, play
    from experiments.agent_runs import saved_episode_set
    from experiments.episode_record import record_episode, record_zone_hours
    from patrol_io.scenario_file import risk_table_paths

    sdir = sweep.settings.scenario
    city = sdir.name
    episodes = saved_episode_set(sweep.out / "episode_set.json", sdir, traffic)
    drawn: list[tuple[str, int, Any]] = []  # (label on the map, run seed, policy)
    if learner is not None:
        algo, seed = learner
        run = sweep.out / "train" / f"{algo}-seed{seed}"
        drawn.append((algo, seed, load_policy(f"{algo}-seed{seed}={run}")))
    drawn.append((REFERENCE_HEURISTIC, 0, load_policy(REFERENCE_HEURISTIC)))
    learned = [p for _, _, p in drawn if isinstance(p, LearnedPolicy)]
    settings, env = env_settings(learned, episodes), None
    try:
        for label, seed, policy in drawn:  # each in its own action space (the tour's: slots)
            env = env_for(env, str(sdir), settings, policy)
            play(env, policy, episodes, EPISODE)
            record_episode(env, folder, scenario=city, policy=label, run_seed=seed)
    finally:
        if env is not None:
            env.close()
    record_zone_hours(risk_table_paths(sdir)["zone_risk"], folder, scenario=city)
    return [f"{label} (seed {seed})" if label != REFERENCE_HEURISTIC else label
            for label, seed, _ in drawn]  # fmt: skip


def record_shifts(folder: Path, cities: dict[str, tuple[PreparedSweep, str]],
                  episodes: list[dict[str, Any]], algos: Sequence[str], *,
                  anything_ran: bool) -> list[str]:  # fmt: skip
    """Record every evaluated city's shift into ``folder`` (``cities``: city -> its sweep and
    evaluation traffic); the summary's notes on what was drawn or why nothing was.

    Skipped where the files are there and no unit ran (the same checkpoints, the same
    episode set: the replay would write the same rows); otherwise they are rewritten.
    """
    if not anything_ran and all((folder / f).is_file() for f in RECORDED):
        return ["maps: the recorded shifts are kept (no unit ran since they were recorded)"]
    for f in RECORDED:
        (folder / f).unlink(missing_ok=True)
    notes = []
    for city, (sweep, traffic) in cities.items():
        drawn = record_city(folder, sweep, traffic, best_learner(episodes, city, algos))
        notes.append(f"maps: {city}, episode {EPISODE} of the evaluation set (traffic mode "
                     f"{traffic}), replayed with {' and '.join(drawn)}")  # fmt: skip
    return notes
