"""`patrol experiments run|list`: one experiment of the study, from its config to its folder.

:func:`run_experiment` expands the config (``experiments.study_config``), runs
every unit that is not finished (locally, ``jobs`` at a time, or on Ray: the
sweep's own machinery, so a killed run, re-run, finishes the rest), then
gathers what the units wrote into ``RUNS_DIR/experiments/<name>/``
(``experiments.study_files``): ``curves.csv``, ``episodes.csv``, the tables and
``summary.json`` (``experiments.study_tables``), with ``run.json`` and ``config.yaml``;
then replays one evaluation shift per city for the maps (``experiments.study_replay``)
and draws the folder's figures and maps (``experiments.study_figures``, ``study_maps``).
"""

from __future__ import annotations

import csv
import dataclasses
import re
import shlex
import time
from pathlib import Path
from typing import Any

from experiments import study_config, study_replay, study_tables, sweep
from experiments.patrol_runs import EPISODE_COLUMNS
from experiments.runinfo import write_run_info
from experiments.study_config import Expansion, StudyConfig
from experiments.study_files import (
    CURVE_COLUMNS,
    CURVES_FILE,
    EPISODE_KEYS,
    EPISODES_FILE,
    Summary,
    experiment_dir,
    write_summary,
)
from experiments.sweep_run import PreparedSweep, execute, failed, prepare_sweep

_SEEDED = re.compile(r"^(?P<algo>.+)-seed(?P<seed>\d+)$")
DEFAULT_RISK = "scenario"  # the forecaster column: the scenario's own risk tables


@dataclasses.dataclass
class Plan:
    """An experiment's units: each city's prepared sweep and the evaluations it adds."""

    expansion: Expansion
    sweeps: dict[str, PreparedSweep]  # city -> its sweep
    extra: list[tuple[sweep.Unit, dict[str, Any]]]  # unit, the keys of its rows
    inputs: list[Path] = dataclasses.field(default_factory=list)  # more files run.json hashes

    @property
    def units(self) -> list[sweep.Unit]:
        return [u for p in self.sweeps.values() for u in p.units] + [u for u, _ in self.extra]


def plan(cfg: StudyConfig, budget: str, *, runs_dir: Path, build_dir: str | None = None,
         jobs: int = 1, ray: str | None = None) -> Plan:  # fmt: skip
    """Expand the config and prepare its sweeps (episode sets drawn or kept, run.json written)."""
    from experiments.paths import resolve_scenario

    cities = cfg.budget(budget).cities
    dirs = {c.scenario: resolve_scenario(c.scenario, build_dir).resolve() for c in cities}
    exp = study_config.expand(cfg, budget, runs_dir=runs_dir, scenario_dirs=dirs, jobs=jobs,
                              ray=ray)  # fmt: skip
    _check_variants(cfg, exp)
    sweeps = {s.city.scenario: prepare_sweep(s.settings, prefix=f"{s.key}/") for s in exp.sweeps}
    extra: list[tuple[sweep.Unit, dict[str, Any]]] = []
    for v in cfg.variants:  # variant by variant over the cities: a stopped run has whole ones
        for s in exp.sweeps:
            p = sweeps[s.city.scenario]
            native = _keys(s.city.scenario, s.city.scenario, s.city.eval_traffic, 1.0)
            for u in study_config.variant_units(p.units, (v,), p.out, f"{s.key}/"):
                extra.append((u, {} if u.is_train else native))
    for s in exp.sweeps:
        p = sweeps[s.city.scenario]
        if cfg.analysis == "noise":
            for u in study_config.noise_units(
                p.units, cfg.noise_levels(budget), p.out, f"{s.key}/"
            ):
                level = float(u.name.split("/")[-2].removeprefix("noise-"))
                extra.append(
                    (u, _keys(s.city.scenario, s.city.scenario, s.city.eval_traffic, level))
                )
            for u in study_config.noise_trained_units(
                p.units, exp.budget.train_noise, p.out, f"{s.key}/"
            ):
                level = study_config.noise_trained_level(u.folder.name)
                keys = _keys(s.city.scenario, s.city.scenario, s.city.eval_traffic, level)
                extra.append((u, {} if u.is_train else keys))
        if cfg.analysis == "cross-city":
            for other in exp.sweeps:
                if other.city.scenario == s.city.scenario:
                    continue  # the native runs
                src = sweeps[other.city.scenario]
                for u in study_config.transfer_units(src.units, p.units, p.out, f"{s.key}/",
                                                     other.city.scenario):  # fmt: skip
                    keys = _keys(other.city.scenario, s.city.scenario, s.city.eval_traffic, 1.0)
                    extra.append((u, keys))
    return Plan(exp, sweeps, extra)


def _check_variants(cfg: StudyConfig, exp: Expansion) -> None:
    """Build every variant's training config, so that a bad override fails before any unit."""
    from experiments.agent_runs import train_config

    for v in cfg.variants:
        for s in exp.sweeps:
            for algo in cfg.algos:
                try:
                    train_config(algo, sets=[*s.settings.sets, *v.sets], seed=0,
                                 shifts=s.settings.shifts)  # fmt: skip
                except ValueError as exc:
                    msg = f"{cfg.path}: variant {v.name!r} ({algo}): {exc}"
                    raise study_config.StudyConfigError(msg) from exc


def forecast_phase(p: Plan, budget: str, runs_dir: Path, *, jobs: int, ray: str | None,
                   say: sweep.Report) -> list[sweep.Outcome]:  # fmt: skip
    """forecast-to-patrol, once the sweeps have finished: per city its sources' risk tables
    (made once), the best learner and the steered heuristics on each source's episode set."""
    from agents.episodes import split_dates
    from experiments import study_forecasts as sfc

    cfg = p.expansion.config
    settings = cfg.forecast_settings(
        budget, {c: s.settings.incidents_file for c, s in p.sweeps.items()}
    )
    units = []
    for s in p.expansion.sweeps:
        ps = p.sweeps[s.city.scenario]
        _, held_out = split_dates(ps.settings.scenario, cfg.holdout_days)
        key = settings.key(s.city.scenario, held_out)
        folder = sfc.forecast_dir(runs_dir, s.city.scenario, key)
        tables = sfc.make_sources(ps.settings.scenario, settings, held_out=held_out,
                                  folder=folder, say=say)  # fmt: skip
        p.inputs.append(folder / sfc.SOURCES_FILE)
        learner = sfc.best_learner(ps.units, cfg.algos)
        if learner:
            say(f"forecast {s.city.scenario}: {learner} is the best learner on its own risk")
        for source, u in sfc.forecast_units(ps.units, learner=learner, sources=settings.sources,
                                            steer=settings.steer, out=ps.out,
                                            prefix=f"{s.key}/", tag=key):  # fmt: skip
            sfc.source_episode_set(ps.out / "episode_set.json", tables[source],
                                   tables[sfc.ORACLE], sfc.incidents_file(folder),
                                   u.folder.parent / "episode_set.json")  # fmt: skip
            keys = _keys(s.city.scenario, s.city.scenario, s.city.eval_traffic, 1.0)
            p.extra.append((u, {**keys, "forecaster": source}))
            units.append(u)
    return execute(units, jobs=jobs, ray=ray, say=say)


def _keys(trained_on: str, scenario: str, traffic: str, noise: float) -> dict[str, Any]:
    return {"trained_on": trained_on, "scenario": scenario, "traffic": traffic, "noise": noise,
            "forecaster": DEFAULT_RISK}  # fmt: skip


def run_experiment(name: str, budget: str, *, runs_dir: Path, build_dir: str | None = None,
                   jobs: int = 1, ray: str | None = None, say: sweep.Report = print,
                   partial: bool = False) -> tuple[list[str], Path | None]:  # fmt: skip
    """Run (or finish) the experiment; (lines saying what ran, its folder or None if a unit
    failed: rerunning the same command finishes it). ``partial``: run nothing, and write the
    folder from the units finished so far (an experiment of several sessions, halfway)."""
    from experiments.study_figures import figures_for  # matplotlib: only where figures are drawn
    from experiments.study_maps import maps_for

    t0 = time.perf_counter()
    cfg = study_config.load(name)
    p = plan(cfg, budget, runs_dir=runs_dir, build_dir=build_dir, jobs=jobs, ray=ray)
    partial_note = []
    if partial:
        if cfg.analysis == "forecast-to-patrol":
            msg = (f"{cfg.name}: --partial cannot read forecast-to-patrol, whose forecast units "
                   "are planned only once its sweeps have finished: run it without --partial")  # fmt: skip
            raise study_config.StudyConfigError(msg)
        p, total = finished_part(p), len(p.units)
        outcomes: list[sweep.Outcome] = []
        partial_note = [f"partial: {len(p.units)} of {total} units finished, the tables read "
                        f"those alone (seeds and shifts as they say); `{_command(name, budget, runs_dir, jobs, ray, build_dir)}` "
                        "finishes the rest"]  # fmt: skip
        lines = [partial_note[0]]
    else:
        outcomes = execute(p.units, jobs=jobs, ray=ray, say=say)
        if cfg.analysis == "forecast-to-patrol" and not failed(outcomes):
            outcomes += forecast_phase(p, budget, runs_dir, jobs=jobs, ray=ray, say=say)
        lines = sweep.summary(outcomes)
        if failed(outcomes):
            lines.append(f"experiment {cfg.name} not finished: rerun the same command to finish it")
            return lines, None
    folder = experiment_dir(runs_dir, cfg.name)
    folder.mkdir(parents=True, exist_ok=True)
    episodes = collect_episodes(p)
    curves = collect_curves(p)
    _write_csv(folder / EPISODES_FILE, [*EPISODE_KEYS, *EPISODE_COLUMNS], episodes)
    _write_csv(folder / CURVES_FILE, CURVE_COLUMNS, curves)
    notes = record_fairness(p, folder) if cfg.analysis == "fairness" else []
    tables, claims, more = study_tables.analyse(cfg, budget, episodes, folder)
    if partial:  # a claim is judged on the whole budget only
        claims = [dataclasses.replace(c, verdict="not comparable") for c in claims]
    notes += more
    b = p.expansion.budget
    evaluated = {c.scenario: (p.sweeps[c.scenario], c.eval_traffic) for c in b.cities}
    ran = partial or any(o.status == "ran" for o in outcomes)  # partial: another set of units
    notes += study_replay.record_shifts(folder, evaluated, episodes, cfg.algos,
                                        anything_ran=ran)  # fmt: skip
    figures, maps = figures_for(folder), maps_for(folder)
    summary = Summary(
        experiment=cfg.name, title=cfg.title, budget=budget,
        command=_command(name, budget, runs_dir, jobs, ray, build_dir), seeds=p.expansion.seeds,
        scenarios=[c.scenario for c in b.cities], dates=_dates(p),
        traffic={c.scenario: f"train {c.train_traffic}, evaluate {c.eval_traffic}"
                 for c in b.cities},
        wall_s=time.perf_counter() - t0, tables=tables, figures=figures, maps=maps, claims=claims,
        notes=[*partial_note, *cfg.notes_for(budget), *notes],
    )  # fmt: skip
    write_summary(folder, summary)
    write_run_info(folder, config={"experiment": cfg.name, "budget": budget,
                                   "config": cfg.path.read_text(), "sweeps":
                                   {c: str(s.out) for c, s in p.sweeps.items()}},
                   seed=0, inputs=[cfg.path, *[s.out / "episode_set.json" for s in p.sweeps.values()], *p.inputs])  # fmt: skip
    lines.append(f"wrote {folder}")
    return lines, folder


def finished_part(p: Plan) -> Plan:
    """The plan's finished units alone (an evaluation only with its training run finished)."""
    done = {u.name for u in p.units if u.finished() is not None}
    keep = [u.name for u in p.units if u.name in done and (u.needs is None or u.needs in done)]
    sweeps = {c: dataclasses.replace(s, units=[u for u in s.units if u.name in keep])
              for c, s in p.sweeps.items()}  # fmt: skip
    return Plan(p.expansion, sweeps, [(u, k) for u, k in p.extra if u.name in keep], p.inputs)


def _command(name: str, budget: str, runs_dir: Path, jobs: int, ray: str | None,
             build_dir: str | None = None) -> str:  # fmt: skip
    """The command line that reproduces the folder (a rerun skips what is done)."""
    argv = ["patrol", "experiments", "run", name, "--budget", budget, "--runs-dir", str(runs_dir)]
    argv += ["--build-dir", str(build_dir)] if build_dir else []
    argv += ["--jobs", str(jobs)] if ray is None else ["--ray", *([ray] if ray else [])]
    return shlex.join(argv)


def _dates(p: Plan) -> dict[str, Any]:
    from agents.episodes import EpisodeSet, split_dates

    out = {}
    for city, s in p.sweeps.items():
        train, held_out = split_dates(s.settings.scenario, p.expansion.config.holdout_days)
        used = EpisodeSet.load(s.out / "episode_set.json")
        out[city] = {"train": [train[0], train[-1]], "eval": sorted({e.date for e in used.episodes}),
                     "held_out": [held_out[0], held_out[-1]], "shift": used.shift}  # fmt: skip
    return out


def collect_episodes(p: Plan) -> list[dict[str, Any]]:
    """Every evaluation row of the experiment's policies, with the keys that tell them apart."""
    cfg = p.expansion.config
    wanted = set(cfg.algos) | set(cfg.heuristics) | set(cfg.forecast.get("steer", []))
    wanted |= {study_config.noise_trained_name(a, lvl) for a in cfg.algos
               for lvl in p.expansion.budget.train_noise}  # fmt: skip
    wanted |= {n for a in cfg.algos for v in cfg.variants for n in v.policies(a)}
    sources: list[tuple[sweep.Unit, dict[str, Any]]] = []
    for s in p.expansion.sweeps:
        keys = _keys(s.city.scenario, s.city.scenario, s.city.eval_traffic, 1.0)
        sources += [(u, keys) for u in p.sweeps[s.city.scenario].units if not u.is_train]
    rows = []
    for u, keys in [*sources, *((u, k) for u, k in p.extra if not u.is_train)]:
        for r in _read_csv(u.folder / "episodes.csv"):
            m = _SEEDED.match(r["policy"])
            algo, seed = (m["algo"], m["seed"]) if m else (r["policy"], "")
            if algo in wanted:
                rows.append({**keys, "algo": algo, "run_seed": seed, **r})
    return rows


def record_fairness(p: Plan, folder: Path) -> list[str]:
    """fairness.csv and gpi.csv from every native evaluation's patrol time per edge and
    incident points (``experiments.study_fairness``); the notes on each city's zones."""
    import pandas as pd

    from experiments import study_fairness
    from experiments.patrol_runs import EDGE_TIME_FILE, EPISODE_INCIDENTS_FILE
    from experiments.study_files import FAIRNESS_FILE, GPI_FILE
    from patrol_io.data_dir import resolve_data_dir

    cfg = p.expansion.config
    wanted = set(cfg.algos) | set(cfg.heuristics)
    for name in (FAIRNESS_FILE, GPI_FILE):
        (folder / name).unlink(missing_ok=True)
    notes = []
    for city, s in p.sweeps.items():
        times, points = [], []
        for u in s.units:
            if u.is_train:
                continue
            t = pd.read_csv(u.folder / EDGE_TIME_FILE, dtype={"edge_id": str, "policy": str})
            seeded = t["policy"].str.extract(_SEEDED.pattern)
            t["algo"] = seeded["algo"].fillna(t["policy"])
            t["run_seed"] = seeded["seed"].fillna("")
            times.append(t[t["algo"].isin(wanted)])
            points.append(pd.read_csv(u.folder / EPISODE_INCIDENTS_FILE))
        edge_time = pd.concat(times, ignore_index=True)
        inc = pd.concat(points, ignore_index=True)
        # every policy replays the same incidents of an episode: one policy's are the shift's
        inc = inc[inc["policy"] == inc.groupby("episode")["policy"].transform("first")]
        notes += study_fairness.write_city(folder, s.settings.scenario, city, edge_time, inc,
                                           resolve_data_dir())  # fmt: skip
    return notes


def collect_curves(p: Plan) -> list[dict[str, Any]]:
    """Reward per training shift of every trained run of the experiment."""
    rows = []
    trained = [(city, u) for city, s in p.sweeps.items() for u in s.units]
    trained += [(u.name.split("/")[0], u) for u, _ in p.extra if "/variants/" in u.name]
    for city, u in trained:
        if u.is_train:
            algo, seed = _SEEDED.match(u.folder.name).groups()  # type: ignore[union-attr]
            for k, r in enumerate(_read_csv(u.folder / "episodes.csv")):
                rows.append({"scenario": city, "policy": u.folder.name, "algo": algo,
                             "seed": seed, "shift": k, "reward": r["reward"]})  # fmt: skip
    return rows


def status(cfg: StudyConfig, budget: str, *, runs_dir: Path,
           build_dir: str | None = None) -> tuple[int, int, str]:  # fmt: skip
    """(finished units, all units, a word on the folder) without preparing anything."""
    from experiments.paths import resolve_scenario

    try:
        dirs = {c.scenario: resolve_scenario(c.scenario, build_dir).resolve()
                for c in cfg.budget(budget).cities}  # fmt: skip
    except FileNotFoundError as exc:
        return 0, 0, f"not built: {str(exc).split(': run ')[-1]}"
    exp = study_config.expand(cfg, budget, runs_dir=runs_dir, scenario_dirs=dirs)
    base: dict[str, list[sweep.Unit]] = {}
    for s in exp.sweeps:
        base[s.city.scenario] = sweep.units(
            s.settings.out or Path(), scenario=s.settings.scenario,
            cpus=dict.fromkeys(s.settings.algos, 1), seeds=s.settings.seeds, sets=s.settings.sets,
            shifts=s.settings.shifts, heuristics=s.settings.heuristics,
            episodes=s.settings.episodes or 0, seed=0,
        )  # fmt: skip
    units = [u for us in base.values() for u in us]
    for s in exp.sweeps:
        out, here = s.settings.out or Path(), base[s.city.scenario]
        units += study_config.variant_units(here, cfg.variants, out, "")
        if cfg.analysis == "noise":
            units += study_config.noise_units(here, cfg.noise_levels(budget), out, "")
            units += study_config.noise_trained_units(here, exp.budget.train_noise, out, "")
        if cfg.analysis == "cross-city":
            for city, there in base.items():
                if city != s.city.scenario:
                    units += study_config.transfer_units(there, here, out, "", city)
        if cfg.analysis == "forecast-to-patrol":
            units += _forecast_status_units(cfg, budget, s, here)
    done = sum(u.finished() is not None for u in units)
    folder = experiment_dir(runs_dir, cfg.name)
    word = "summary written" if (folder / "summary.json").is_file() else "no summary yet"
    return done, len(units), word


def _forecast_status_units(cfg: StudyConfig, budget: str, s: study_config.CitySweep,
                           base: list[sweep.Unit]) -> list[sweep.Unit]:  # fmt: skip
    """forecast-to-patrol's units of one city, named as the run names them (nothing made)."""
    from agents.episodes import split_dates
    from experiments.study_forecasts import best_learner, forecast_units

    settings = cfg.forecast_settings(budget, {s.city.scenario: s.settings.incidents_file})
    _, held_out = split_dates(s.settings.scenario, cfg.holdout_days)
    found = forecast_units(base, learner=best_learner(base, cfg.algos), sources=settings.sources,
                           steer=settings.steer, out=s.settings.out or Path(), prefix="",
                           tag=settings.key(s.city.scenario, held_out))  # fmt: skip
    return [u for _, u in found]


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _write_csv(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
