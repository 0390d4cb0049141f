"""The study's experiments as data: ``experiments/configs/<name>.yaml`` and its expansion.

A config names what an experiment compares (``analysis``, ``algos``,
``heuristics``, ``compare`` pairs, ``noise`` levels, the study's ``claims``)
and, per named budget (``quick``, ``paper``), the seeds, the training shifts,
the evaluation episodes and the cities with their training and evaluation
traffic modes. :func:`expand` turns one (config, budget) into sweep units
(``experiments.sweep``):

- one sweep per city (``experiments.sweep_run``): a training run per (algorithm,
  seed), its evaluation and the heuristics', on one saved set of held-out shifts
  (the shipped configs all name the five heuristics, so that they find one
  heuristics unit finished: another list evaluates them again).
  The sweep's folder, ``RUNS_DIR/experiments/_sweeps/<city>/<budget key>/``, is
  keyed by what its units depend on (shifts, episodes, traffic modes, observation,
  shift, held-out days), so experiments of the same budget share their trained runs
  and evaluations: ``ddqn-vs-ppo`` does not train DDQN again after ``dqn-vs-ddqn``.
- ``noise``: every evaluation again at each telemetry noise level (``--noise``), and at
  the budget's ``train_noise`` levels every learner trained again at that level and
  evaluated there (its runs ``<algo>-noise<L>-seed<k>``).
- ``cross-city``: every trained run of one city evaluated on the other's episode set.
- ``variants`` (a ``compare`` experiment's ablations): every learner trained again with each
  variant's ``set:`` overrides on top of the config's (an action space, an observation, a
  warm start), and evaluated on the sweep's episode set, as policy ``<algo>_<variant>``; a
  warm-started variant's imitation checkpoint beside it, as ``<algo>_<variant>_imitation``.

Training dates are the scenario's window less its last ``holdout_days`` dates,
which are the held-out evaluation dates (``agents.episodes.split_dates``).
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from experiments import sweep
from experiments.study_files import EXPERIMENTS_SUBDIR
from experiments.sweep import SWEEP_HEURISTICS
from experiments.sweep_run import SweepSettings

if TYPE_CHECKING:
    from experiments.study_forecasts import ForecastSettings

ANALYSES = ("compare", "baselines", "cross-city", "noise", "fairness", "forecast-to-patrol")
TRAFFIC_MODES = ("micro", "replay", "none")
SWEEPS_SUBDIR = "_sweeps"


class StudyConfigError(ValueError):
    """An experiment config that is missing or malformed."""


@dataclass(frozen=True)
class City:
    scenario: str
    train_traffic: str
    eval_traffic: str
    # the real incidents the held-out shifts replay: a path under RUNS_DIR (``make ingest``
    # writes data/<city>/incidents.parquet) or absolute; None: the env's sampled incidents
    incidents: str | None = None


@dataclass(frozen=True)
class Budget:
    name: str
    seeds: int
    shifts: int
    episodes: int
    cities: tuple[City, ...]
    noise: tuple[float, ...] = ()  # the noise levels at this budget (default: the config's)
    stgcn_epochs: int = 80  # forecast-to-patrol: the ST-GCN's training epochs at this budget
    notes: tuple[str, ...] = ()  # what the report says of this budget only (e.g. DC's mode)
    train_noise: tuple[float, ...] = ()  # noise: the levels learners also train at


@dataclass(frozen=True)
class Variant:
    """An ablation of the config's learners: a name and the ``set:`` overrides it adds."""

    name: str
    sets: tuple[str, ...]

    @property
    def warm(self) -> bool:
        """Whether it starts from demonstrations (its imitation checkpoint is evaluated too)."""
        return any(s.replace(" ", "").startswith("warm_start.source=") and
                   s.partition("=")[2].strip() != "none" for s in self.sets)  # fmt: skip

    def policies(self, algo: str) -> tuple[str, ...]:
        """The policy names it evaluates for ``algo``: the trained one, then its imitation."""
        name = f"{algo}_{self.name}"
        return (name, f"{name}_imitation") if self.warm else (name,)


@dataclass(frozen=True)
class Claim:
    """One of the study's claims and how to check it (``analysis`` reads the keys it knows)."""

    claim: str
    study: str
    check: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StudyConfig:
    name: str
    title: str
    analysis: str
    algos: tuple[str, ...]
    heuristics: tuple[str, ...]
    budgets: dict[str, Budget]
    compare: tuple[tuple[str, str], ...] = ()
    noise: tuple[float, ...] = ()
    obs_mode: str = "local"
    shift: str = "EVENING"
    holdout_days: int = 7
    sets: tuple[str, ...] = ()
    variants: tuple[Variant, ...] = ()
    claims: tuple[Claim, ...] = ()
    notes: tuple[str, ...] = ()
    forecast: dict[str, Any] = field(default_factory=dict)  # forecast-to-patrol's sources
    path: Path = Path()

    def forecast_settings(self, budget: str, incidents: dict[str, str | None]) -> ForecastSettings:
        """forecast-to-patrol: its sources, steered heuristics and cities, at ``budget``;
        ``incidents``: each city's incidents file as its sweep resolved it (the one file the
        held-out shifts replay and the forecasts fit on; None: the synthetic Hawkes log)."""
        from experiments.study_forecasts import CityData, ForecastSettings

        f, b = self.forecast, self.budget(budget)
        history = {name: str(c["history_start"]) for name, c in dict(f.get("cities", {})).items()}
        cities = {c.scenario: CityData(history[c.scenario], incidents.get(c.scenario))
                  for c in b.cities}  # fmt: skip
        return ForecastSettings(tuple(f["sources"]), tuple(f.get("steer", [])), cities,
                                stgcn_epochs=b.stgcn_epochs)  # fmt: skip

    def notes_for(self, budget: str) -> tuple[str, ...]:
        """The report's notes at ``budget``: the config's own, then the budget's."""
        return (*self.notes, *self.budget(budget).notes)

    def noise_levels(self, budget: str) -> tuple[float, ...]:
        """The telemetry noise levels evaluated at ``budget`` (1: as the agents trained)."""
        return self.budget(budget).noise or self.noise

    def budget(self, name: str) -> Budget:
        if name not in self.budgets:
            msg = f"{self.path}: no budget {name!r}; it has {sorted(self.budgets)}"
            raise StudyConfigError(msg)
        return self.budgets[name]


def configs_dir() -> Path:
    return Path(str(resources.files("experiments") / "configs"))


def config_names() -> list[str]:
    return sorted(p.stem for p in configs_dir().glob("*.yaml"))


def load(name_or_path: str | Path) -> StudyConfig:
    """A config by name (``experiments/configs/<name>.yaml``) or path, checked."""
    path = Path(name_or_path)
    if not path.is_file():
        path = configs_dir() / f"{name_or_path}.yaml"
    if not path.is_file():
        msg = f"no experiment config {name_or_path!r}: choose from {config_names()}"
        raise StudyConfigError(msg)
    raw = yaml.safe_load(path.read_text()) or {}
    try:
        return _parse(path, dict(raw))
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, StudyConfigError):
            raise
        raise StudyConfigError(f"{path}: {type(exc).__name__}: {exc}") from exc


def _parse(path: Path, raw: dict[str, Any]) -> StudyConfig:
    from agents.baselines import POLICIES
    from agents.config import CONFIG_CLASSES

    def need(cond: bool, what: str) -> None:
        if not cond:
            raise StudyConfigError(f"{path}: {what}")

    analysis = raw.pop("analysis")
    need(analysis in ANALYSES, f"analysis {analysis!r} is not one of {ANALYSES}")
    algos = tuple(raw.pop("algos", []))
    need(set(algos) <= set(CONFIG_CLASSES), f"algos {list(algos)}: of {sorted(CONFIG_CLASSES)}")
    heuristics = tuple(raw.pop("heuristics", SWEEP_HEURISTICS))  # oracle-plan may join them
    need(set(heuristics) <= set(POLICIES), f"heuristics {list(heuristics)}: of {sorted(POLICIES)}")
    compare = []
    for item in raw.pop("compare", []):
        a, sep, b = str(item).partition(":")
        need(bool(sep and a and b), f"compare {item!r} is not A:B (e.g. ppo:ddqn)")
        compare.append((a, b))
    budgets = {}
    for bname, b in dict(raw.pop("budgets")).items():
        cities = []
        for scenario, modes in dict(b.pop("cities")).items():
            modes = dict(modes or {})
            city = City(scenario, modes.pop("train", "replay"), modes.pop("eval", "micro"),
                        modes.pop("incidents", None))  # fmt: skip
            need(not modes, f"budget {bname}, city {scenario}: unknown keys {sorted(modes)}")
            need(city.train_traffic in TRAFFIC_MODES and city.eval_traffic in TRAFFIC_MODES,
                 f"budget {bname}, city {scenario}: traffic of {TRAFFIC_MODES}")  # fmt: skip
            cities.append(city)
        budgets[bname] = Budget(bname, int(b.pop("seeds")), int(b.pop("shifts")),
                                int(b.pop("episodes")), tuple(cities),
                                tuple(float(x) for x in b.pop("noise", [])),
                                int(b.pop("stgcn_epochs", 80)),
                                tuple(str(n) for n in b.pop("notes", [])),
                                tuple(float(x) for x in b.pop("train_noise", [])))  # fmt: skip
        need(not b, f"budget {bname}: unknown keys {sorted(b)}")
        need(budgets[bname].seeds >= 1 and budgets[bname].episodes >= 1,
             f"budget {bname}: at least one seed and one episode")  # fmt: skip
    claims = tuple(Claim(c.pop("claim"), str(c.pop("study")), dict(c.pop("check", {})))
                   for c in raw.pop("claims", []))  # fmt: skip
    variants = tuple(Variant(str(n), tuple(str(x) for x in (v or [])))
                     for n, v in dict(raw.pop("variants", {}) or {}).items())  # fmt: skip
    for v in variants:
        need(analysis == "compare", f"variants are a compare experiment's ablations, not "
             f"{analysis!r}'s")  # fmt: skip
        need(bool(re.fullmatch(r"[a-z0-9_]+", v.name)) and bool(v.sets),
             f"variant {v.name!r}: a name of a-z, 0-9 and _ with at least one `set:` override")  # fmt: skip
    named = {*algos, *heuristics, *(n for a in algos for v in variants for n in v.policies(a))}
    for a, b in compare:
        need(a in named and b in named, f"compare {a}:{b}: the pair must name the config's "
             f"policies, of {sorted(named)}")  # fmt: skip
    cfg = StudyConfig(
        name=path.stem, title=raw.pop("title"), analysis=analysis, algos=algos,
        heuristics=heuristics, budgets=budgets, compare=tuple(compare),
        noise=tuple(float(x) for x in raw.pop("noise", [])),
        obs_mode=raw.pop("obs_mode", "local"), shift=raw.pop("shift", "EVENING"),
        holdout_days=int(raw.pop("holdout_days", 7)), sets=tuple(raw.pop("set", [])),
        variants=variants, claims=claims, notes=tuple(raw.pop("notes", [])), forecast=dict(raw.pop("forecast", {})),
        path=path,
    )  # fmt: skip
    need(not raw, f"unknown keys {sorted(raw)}")
    if analysis == "forecast-to-patrol":
        _check_forecast(cfg, need)
    need(analysis != "noise" or bool(cfg.noise), "a noise experiment needs noise levels")
    for bud in budgets.values():
        need(not bud.train_noise or (analysis == "noise" and set(bud.train_noise) <= set(
             cfg.noise_levels(bud.name)) - {1.0}), f"budget {bud.name}: train_noise is for a "
             "noise experiment, at levels it evaluates (not 1)")  # fmt: skip
    need(analysis != "cross-city" or all(len(b.cities) >= 1 for b in budgets.values()),
         "a cross-city experiment needs cities")  # fmt: skip
    return cfg


def _check_forecast(cfg: StudyConfig, need: Any) -> None:
    """A forecast-to-patrol config: known sources (uniform and the oracle among them), steered
    heuristics, and an incident history for every city of every budget."""
    from agents.baselines import POLICIES
    from experiments.study_forecasts import ORACLE, SOURCES, UNIFORM

    f = cfg.forecast
    sources = list(f.get("sources", []))
    need(set(sources) <= set(SOURCES), f"forecast.sources {sources}: of {list(SOURCES)}")
    need({ORACLE, UNIFORM} <= set(sources),
         "forecast.sources needs uniform and oracle (the margin is measured between them)")  # fmt: skip
    steer = list(f.get("steer", []))
    need(set(steer) <= set(POLICIES), f"forecast.steer {steer}: of {sorted(POLICIES)}")
    need(bool(steer or cfg.algos), "forecast-to-patrol needs a steered heuristic or a learner")
    cities = dict(f.get("cities", {}))
    for b in cfg.budgets.values():
        for c in b.cities:
            need(c.scenario in cities and "history_start" in (cities[c.scenario] or {}),
                 f"forecast.cities.{c.scenario}: its history_start is missing")  # fmt: skip
    unknown = {k for c in cities.values() for k in c} - {"history_start"}
    need(not unknown, f"forecast.cities: unknown keys {sorted(unknown)} (a city's incidents "
         "are its budget's cities.<city>.incidents, the file the held-out shifts replay)")  # fmt: skip


@dataclass
class CitySweep:
    """One city's sweep of an experiment, and the extra evaluations the experiment adds."""

    city: City
    settings: SweepSettings
    key: str  # the unit-name prefix: <city>/<budget key>


@dataclass
class Expansion:
    config: StudyConfig
    budget: Budget
    sweeps: list[CitySweep]

    @property
    def seeds(self) -> list[int]:
        return list(range(self.budget.seeds))


def expand(
    cfg: StudyConfig, budget: str, *, runs_dir: Path, scenario_dirs: dict[str, Path], jobs: int = 1,
    ray: str | None = None,
) -> Expansion:  # fmt: skip
    """The sweeps of (config, budget); ``scenario_dirs``: each city's built folder."""
    b = cfg.budget(budget)
    sweeps = []
    for city in b.cities:
        budget_key = (f"{b.shifts}shifts-{b.episodes}ep-train-{city.train_traffic}"
                      f"-eval-{city.eval_traffic}-{cfg.obs_mode}-{cfg.shift.lower()}"
                      f"-holdout{cfg.holdout_days}")  # fmt: skip
        if city.incidents:
            budget_key += "-real-incidents"
        budget_key += _sets_key(cfg.sets)
        key = f"{city.scenario}/{budget_key}"
        sets = [f"env.traffic={city.train_traffic}", f"env.obs_mode={cfg.obs_mode}",
                f"env.shift={cfg.shift}", f"env.holdout_days={cfg.holdout_days}",
                "logger.progress=false", *cfg.sets]  # fmt: skip
        sweeps.append(CitySweep(city, SweepSettings(
            scenario=scenario_dirs[city.scenario], algos=list(cfg.algos),
            seeds=list(range(b.seeds)), shifts=b.shifts, sets=sets,
            heuristics=list(cfg.heuristics), episodes=b.episodes, seed=0,
            traffic=city.eval_traffic, compare=[],
            incidents_file=_incidents_file(city, Path(runs_dir)),
            out=Path(runs_dir) / EXPERIMENTS_SUBDIR / SWEEPS_SUBDIR / key, jobs=jobs, ray=ray,
        ), key))  # fmt: skip
    return Expansion(cfg, b, sweeps)


def _sets_key(sets: tuple[str, ...]) -> str:
    """The config's own ``set:`` overrides in its sweeps' folder name, so that runs trained
    with other settings (an action space, a warm start) never share a folder with the
    defaults' runs: ``env.action_space=targets`` → ``-action_space-targets``."""
    words = []
    for item in sets:
        key, _, value = item.partition("=")
        words.append(re.sub(r"[^A-Za-z0-9._]+", "-", f"{key.rpartition('.')[2]}-{value}"))
    name = "-".join(words)
    if len(name) > 48:
        name = hashlib.sha256("\n".join(sets).encode()).hexdigest()[:10]
    return f"-{name}" if name else ""


def _incidents_file(city: City, runs_dir: Path) -> str | None:
    """The city's incidents file (under ``runs_dir`` unless absolute), refused when missing."""
    if not city.incidents:
        return None
    path = Path(city.incidents)
    path = path if path.is_absolute() else runs_dir / path
    if not path.is_file():
        msg = (f"{city.scenario}: the held-out shifts replay the real incidents of {path}, "
               "which is missing: make ingest CITY=<city> RUNS_DIR=<runs dir> writes it "
               "(docs/incidents.md)")  # fmt: skip
        raise StudyConfigError(msg)
    return str(path.resolve())


def noise_units(base: list[sweep.Unit], levels: tuple[float, ...], out: Path,
                prefix: str) -> list[sweep.Unit]:  # fmt: skip
    """Each evaluation unit of a sweep again at every noise level but 1 (the sweep's own)."""
    found = []
    for level in levels:
        if level == 1.0:
            continue
        for u in base:
            if u.is_train:
                continue
            run = u.folder.name
            folder = out / f"noise-{level:g}" / run
            argv = _with_out(u.argv, folder) + ("--noise", f"{level:g}")
            found.append(sweep.Unit(f"{prefix}noise-{level:g}/{run}", folder, argv,
                                    out / "logs" / f"noise-{level:g}-{run}.log", needs=u.needs,
                                    rows=u.rows, policy=u.policy))  # fmt: skip
    return found


def noise_trained_name(algo: str, level: float) -> str:
    """The algorithm name of a learner trained at telemetry noise × ``level``."""
    return f"{algo}-noise{level:g}"


def noise_trained_level(run: str) -> float:
    """The level of a ``noise_trained_name`` run folder (``<algo>-noise<L>-seed<k>``)."""
    return float(run.rpartition("-noise")[2].partition("-seed")[0])


def noise_trained_units(base: list[sweep.Unit], levels: tuple[float, ...], out: Path,
                        prefix: str) -> list[sweep.Unit]:  # fmt: skip
    """Each trained run of a sweep trained again at every level (``env.telemetry_noise``:
    ``TelemetryConfig.scaled``), and its evaluation at that level on the sweep's shifts."""
    found = []
    for level in levels:
        for u, e, algo, seed in _trained(base):
            run = f"{noise_trained_name(algo, level)}-seed{seed}"
            found += _retrained(u, e, out / "noise-trained", run, prefix,
                                sets=(f"env.telemetry_noise={level:g}",),
                                eval_args=("--noise", f"{level:g}"))  # fmt: skip
    return found


def variant_units(base: list[sweep.Unit], variants: tuple[Variant, ...], out: Path,
                  prefix: str) -> list[sweep.Unit]:  # fmt: skip
    """Each trained run of a sweep trained again with every variant's overrides (its runs
    ``<algo>_<variant>-seed<k>`` in ``<out>/variants/``), and its evaluation on the sweep's
    shifts, a warm start's imitation checkpoint (``imitation.pt``) evaluated beside it."""
    found = []
    for v in variants:
        for u, e, algo, seed in _trained(base):
            run = f"{algo}_{v.name}-seed{seed}"
            imitation = (f"{v.policies(algo)[1]}-seed{seed}",) if v.warm else ()
            found += _retrained(u, e, out / "variants", run, prefix, sets=v.sets,
                                also=imitation)  # fmt: skip
    return found


def _trained(base: list[sweep.Unit]) -> list[tuple[sweep.Unit, sweep.Unit, str, str]]:
    """(training unit, its evaluation, algorithm, seed) of every evaluated run of a sweep."""
    evals = {u.needs: u for u in base if u.needs}
    return [(u, evals[u.name], *u.folder.name.rpartition("-seed")[::2])
            for u in base if u.is_train and u.name in evals]  # fmt: skip


def _retrained(u: sweep.Unit, e: sweep.Unit, folder: Path, run: str, prefix: str, *,
               sets: tuple[str, ...], eval_args: tuple[str, ...] = (),
               also: tuple[str, ...] = ()) -> list[sweep.Unit]:  # fmt: skip
    """A sweep's training unit ``u`` again as ``run`` in ``folder``/train with more ``sets``,
    and its evaluation ``e`` again on the new run (plus ``eval_args``); ``also``: policy
    names of the new run's ``imitation.pt`` evaluated beside it."""
    train, ev = folder / "train" / run, folder / "eval" / run
    argv = list(u.argv)  # `agents train ... --set <sets>`: the sets come last
    argv[argv.index("--run-dir") + 1] = str(train)
    name = f"{prefix}{folder.name}/train/{run}"
    trained = sweep.Unit(name, train, (*argv, *sets), folder.parent / "logs" / f"train-{run}.log",
                         cpus=u.cpus)  # fmt: skip
    policies = [f"{run}={train}", *(f"{a}={train / 'imitation.pt'}" for a in also)]
    argv = list(_with_out(e.argv, ev))
    at = argv.index("--policy") + 1
    argv[at : at + 1] = policies
    evaluated = sweep.Unit(f"{prefix}{folder.name}/eval/{run}", ev, (*argv, *eval_args),
                           folder.parent / "logs" / f"eval-{run}.log", needs=name,
                           rows=frozenset((p.partition("=")[0], k) for p in policies
                                          for _, k in e.rows),
                           policy=train / "policy.pt")  # fmt: skip
    return [trained, evaluated]


def transfer_units(source: list[sweep.Unit], target: list[sweep.Unit], out: Path,
                   prefix: str, source_name: str) -> list[sweep.Unit]:  # fmt: skip
    """Every trained run of the source city's sweep on the target city's episode set."""
    evals = {u.needs: u for u in target if u.needs}
    template = next(iter(evals.values()), None)
    if template is None:
        return []
    found = []
    for u in source:
        if not u.is_train:
            continue
        run = u.folder.name
        folder = out / f"transfer-from-{source_name}" / run
        argv = list(template.argv)
        argv[argv.index("--policy") + 1] = f"{run}={u.folder}"
        found.append(sweep.Unit(f"{prefix}transfer-from-{source_name}/{run}", folder,
                                _with_out(tuple(argv), folder),
                                out / "logs" / f"transfer-{source_name}-{run}.log", needs=u.name,
                                rows=frozenset((run, e) for _, e in template.rows),
                                policy=u.folder / "policy.pt"))  # fmt: skip
    return found


def _with_out(argv: tuple[str, ...], folder: Path) -> tuple[str, ...]:
    a = list(argv)
    a[a.index("--out") + 1] = str(folder)
    return tuple(a)
