"""A whole sweep: its settings, its folder, its units run, its table.

``run_sweep(SweepSettings(...), say)`` is `patrol agents sweep` without the
argument parsing: every config is built first (a bad ``--set`` fails before any
unit starts), a folder that holds a sweep with other settings is refused, the
episode set is kept from an earlier run (or copied, or drawn), the units of
``experiments.sweep`` run (skipping the finished ones), and the table is
written once every unit has. The study's experiments (``experiments.study``)
prepare several sweeps with :func:`prepare_sweep` and run all their units at once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from agents.config import TrainConfig
from agents.episodes import EpisodeSet
from experiments import sweep
from experiments.agent_runs import new_episode_set, saved_episode_set, scenario_inputs, train_config
from experiments.runinfo import write_run_info
from experiments.sweep import SWEEP_HEURISTICS

# what a sweep's output depends on: a rerun with other values would mix two studies
SWEEP_FIXED = ("scenario", "set", "shifts", "episodes", "seed", "traffic", "incidents_file")


@dataclass
class SweepSettings:
    """What `patrol agents sweep` is asked (its flags, parsed)."""

    scenario: Path  # a built scenario folder
    algos: list[str]
    seeds: list[int]
    shifts: int | None = None
    sets: list[str] = field(default_factory=list)
    heuristics: list[str] = field(default_factory=lambda: list(SWEEP_HEURISTICS))
    episode_set: str | None = None
    episodes: int | None = None
    seed: int = 0
    incidents_file: str | None = None
    traffic: str | None = None
    compare: list[tuple[str, str]] | None = None
    out: Path | None = None
    runs_dir: Path = Path("runs")
    jobs: int = 1
    ray: str | None = None


@dataclass
class PreparedSweep:
    """A sweep's folder, its units and the number of evaluation episodes each unit drives."""

    settings: SweepSettings
    out: Path
    units: list[sweep.Unit]
    episodes: int


def prepare_sweep(s: SweepSettings, *, prefix: str = "") -> PreparedSweep:
    """Check the settings, build every config, fix the episode set, write run.json; the units."""
    from agents.baselines import POLICIES

    if not s.seeds or s.jobs < 1:
        raise ValueError(f"a sweep needs at least one seed and one job, not {s.seeds}, {s.jobs}")
    sdir = s.scenario.resolve()
    # every config is built here, so a bad --set fails before any unit starts
    cfgs = {a: train_config(a, sets=s.sets, seed=s.seeds[0], shifts=s.shifts) for a in s.algos}
    unknown = sorted(set(s.heuristics) - set(POLICIES))
    if unknown:
        raise ValueError(f"unknown heuristics {unknown}; choose from {sorted(POLICIES)}")
    if s.episode_set and s.incidents_file:
        raise ValueError("--incidents-file is for a new episode set, not with --episode-set")
    if not cfgs:
        raise ValueError("a sweep needs at least one algorithm")
    first = next(iter(cfgs.values()))
    if len({(c.env.shift, c.env.holdout_days) for c in cfgs.values()}) > 1:
        raise ValueError("the algorithms' configs train on different shifts or held-out days")
    shifts = first.collector.total_shifts
    out = Path(s.out or s.runs_dir / "agents" / sdir.name
               / f"sweep-{'-'.join(s.algos)}-{shifts}shifts").resolve()  # fmt: skip
    config = {
        "scenario": str(sdir), "algos": s.algos, "seeds": s.seeds, "shifts": s.shifts,
        "set": list(s.sets), "heuristics": s.heuristics, "episodes": s.episodes,
        "seed": s.seed, "episode_set": s.episode_set, "traffic": s.traffic,
        "incidents_file": s.incidents_file, "jobs": s.jobs, "ray": s.ray,
        "train": {a: dataclasses.asdict(c) for a, c in cfgs.items()},
    }  # fmt: skip
    same_sweep(out, config)
    episodes = sweep_episode_set(s, sdir, out, first)
    n = len(episodes.episodes) if s.episodes is None else min(s.episodes, len(episodes.episodes))
    write_run_info(out, config=config, seed=s.seeds[0],
                   inputs=[*scenario_inputs(sdir), out / "episode_set.json"])  # fmt: skip
    units = sweep.units(
        out, scenario=sdir, cpus={a: c.collector.workers for a, c in cfgs.items()}, seeds=s.seeds,
        sets=s.sets, shifts=s.shifts, heuristics=s.heuristics, episodes=n, seed=s.seed,
        prefix=prefix,
    )  # fmt: skip
    return PreparedSweep(dataclasses.replace(s, scenario=sdir), out, units, n)


def execute(
    units: list[sweep.Unit], *, jobs: int, ray: str | None, say: sweep.Report
) -> list[sweep.Outcome]:
    """Run what is not finished (locally or on Ray); every unit's outcome, in the units' order."""
    todo, skipped = sweep.plan(units, say)
    if ray is not None:
        outcomes = sweep.run_ray(todo, address=ray, say=say) if todo else []
    else:
        outcomes = sweep.run_local(todo, jobs=jobs, say=say)
    return sorted([*skipped, *outcomes], key=lambda o: units.index(o.unit))


def failed(outcomes: list[sweep.Outcome]) -> bool:
    return any(o.status in ("failed", "blocked") for o in outcomes)


def write_table(p: PreparedSweep) -> list[Path]:
    """table.md/csv, paired.md (each algorithm vs the best heuristic unless told) and the
    learning curves, in ``<out>/table``."""
    from agents.results import learning_curves, paired_table, read_rows, result_table, summarise

    s = p.settings
    eval_dirs = [u.folder for u in p.units if not u.is_train]
    table = p.out / "table"
    paths = result_table(eval_dirs, table)
    rows = read_rows(eval_dirs)
    if s.compare is not None:
        pairs = s.compare
    elif s.heuristics:
        # the yardstick is the best of the heuristics' own unit (oracle-plan is the bound)
        name = sweep.heuristic_units(s.heuristics)[0][0]
        best = summarise(read_rows([p.out / "eval" / name]))[0].policy
        pairs = [(a, best) for a in s.algos]
    else:
        pairs = []
    if pairs and p.episodes >= 2:
        paths.append(paired_table(rows, pairs, table))
    paths.append(learning_curves([u.folder for u in p.units if u.is_train],
                                 table / "learning_curves.png", eval_dirs=eval_dirs))  # fmt: skip
    return paths


def run_sweep(s: SweepSettings, say: sweep.Report) -> tuple[list[str], list[Path]]:
    """The whole sweep: (what ran/was skipped/failed, in lines; the table's files, or none
    when a unit failed: rerunning the same settings finishes it)."""
    p = prepare_sweep(s)
    outcomes = execute(p.units, jobs=s.jobs, ray=s.ray, say=say)
    lines = sweep.summary(outcomes)
    if failed(outcomes):
        lines.append(f"table not written: rerun the same command to finish the sweep ({p.out})")
        return lines, []
    return lines, write_table(p)


def same_sweep(out: Path, config: dict[str, Any]) -> None:
    """Refuse to finish a sweep in ``out`` with settings its finished units did not use."""
    saved_path = out / "config.yaml"
    if not saved_path.is_file():
        return
    saved = yaml.safe_load(saved_path.read_text()) or {}
    diffs = [f"{k}: {saved.get(k)!r} there, {config[k]!r} now" for k in SWEEP_FIXED
             if saved.get(k) != config[k]]  # fmt: skip
    if diffs:
        msg = f"{out} holds a sweep with other settings ({'; '.join(diffs)}): use another --out"
        raise ValueError(msg)


def sweep_episode_set(s: SweepSettings, sdir: Path, out: Path, cfg: TrainConfig) -> EpisodeSet:
    """The sweep's one episode set: kept from an earlier run, copied from --episode-set, or drawn."""
    path = out / "episode_set.json"
    if s.episode_set:
        episodes = saved_episode_set(s.episode_set, sdir, s.traffic)
    elif path.is_file():
        return EpisodeSet.load(path)
    else:
        episodes = new_episode_set(sdir, n=s.episodes or 20, seed=s.seed,
                                   shift=cfg.env.shift, holdout_days=cfg.env.holdout_days,
                                   traffic=s.traffic, incidents_file=s.incidents_file)  # fmt: skip
    if path.is_file() and EpisodeSet.load(path) != episodes:
        raise ValueError(f"{path} is another episode set than {s.episode_set}: use another --out")
    episodes.save(path)
    return episodes
