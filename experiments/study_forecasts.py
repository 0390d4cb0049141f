"""The forecast-to-patrol experiment's risk sources and its evaluation units.

Each source is a risk table set in the format of docs/risk.md (``zone_risk``,
``edge_zone``, ``edge_risk``) on the scenario's zones, over the held-out dates
(plus the morning tail), in ``RUNS_DIR/experiments/_forecasts/<city>/<key>/<source>/``:

- ``hour_of_week``: ``patrol data risk``'s hour-of-week average
  (``forecasting.pipeline.risk_from_incidents``), fitted on the history before the
  held-out dates; its ``edge_zone`` (KDE shares of that history) is every forecast's.
- ``long_term``, ``stgcn``: ``patrol forecast export``'s rolling forecasts
  (``forecasting.export.fit_and_export``): fitted on the history before the held-out
  dates, each day forecast from the history before its midnight.
- ``uniform`` and ``oracle``: ``forecasting.space.reference_risk``; the oracle is
  each held-out shift's own incidents, KDE-spread: it steers one row of the table
  and is the risk every row's ``scored_risk_covered`` is measured under; no other
  source reads the held-out shift's incidents.

The incidents are the file the budget's city entry names (``incidents:``, the city's
ingested log, which its held-out shifts replay) or, without one, the scenario's Hawkes
log drawn over the history and the scenario's window (the synthetic city). Each
source's evaluation drives the sweep's saved held-out shifts (same dates, start edges,
seeds) with that source's risk steering the policy (``EnvConfig.risk_dir``), the
shift's incidents replayed, and the oracle's risk scoring (``score_risk_dir``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from experiments import sweep

SOURCES = ("stgcn", "long_term", "hour_of_week", "uniform", "oracle")
ORACLE, UNIFORM = "oracle", "uniform"
FORECASTS_SUBDIR = "_forecasts"
SOURCES_FILE = "sources.json"


@dataclasses.dataclass(frozen=True)
class CityData:
    """Where a city's incident history comes from (a ``forecast.cities`` entry of a config)."""

    history_start: str  # first local date of the history the forecasts fit on
    # the city's ingested incidents.parquet (`patrol data ingest`), the file its held-out
    # shifts replay; None: the scenario's synthetic Hawkes log, drawn here
    incidents: str | None = None


@dataclasses.dataclass(frozen=True)
class ForecastSettings:
    """A config's ``forecast`` block, with the budget's ST-GCN epochs."""

    sources: tuple[str, ...]
    steer: tuple[str, ...]  # heuristics driven by each source (the config's learners too)
    cities: dict[str, CityData]
    stgcn_epochs: int = 80
    seed: int = 0

    def key(self, city: str, held_out: list[str]) -> str:
        """The folder name of one city's tables: what they depend on (the held-out dates, the
        ST-GCN's epochs, the seed; a hash of the city's history and incident files)."""
        import hashlib

        data = json.dumps(dataclasses.asdict(self.cities[city]), sort_keys=True).encode()
        return (f"{held_out[0]}-{held_out[-1]}-stgcn{self.stgcn_epochs}ep-seed{self.seed}"
                f"-{hashlib.sha256(data).hexdigest()[:8]}")  # fmt: skip


def forecast_dir(runs_dir: Path, city: str, key: str) -> Path:
    from experiments.study_files import EXPERIMENTS_SUBDIR

    return Path(runs_dir) / EXPERIMENTS_SUBDIR / FORECASTS_SUBDIR / city / key


def incidents_file(folder: Path) -> Path:
    return folder / "incidents.parquet"


def _incidents(sdir: Path, city: CityData, held_out: list[str], folder: Path, seed: int) -> Path:
    """The city's incidents.parquet: a copy of its ingested log, or the synthetic log."""
    path = incidents_file(folder)
    if path.is_file():
        return path
    if city.incidents:
        given = Path(city.incidents)
        if not given.is_file():
            msg = (f"{sdir.name}: its incidents file {given} is missing: `make ingest` "
                   "(patrol data ingest) writes it (docs/incidents.md)")  # fmt: skip
            raise FileNotFoundError(msg)
        path.write_bytes(given.read_bytes())
        return path
    from forecasting.pipeline import synthetic_incidents_for_scenario
    from sumo_nets.recipes import load_recipe

    recipe = load_recipe(sdir.name)
    synthetic_incidents_for_scenario(
        sdir, start=city.history_start, end=held_out[-1], seed=seed,
        out_csv=folder / "synthetic_incidents.csv.gz", incidents_parquet=path,
        planted_hotspots=recipe.get("hotspots"),
    )  # fmt: skip
    return path


def make_sources(sdir: Path, settings: ForecastSettings, *, held_out: list[str], folder: Path,
                 say: sweep.Report = print) -> dict[str, Path]:  # fmt: skip
    """Each source's risk folder for one city (kept when ``sources.json`` says it is done)."""
    done = folder / SOURCES_FILE
    if done.is_file():
        saved = json.loads(done.read_text())
        if set(settings.sources) <= set(saved["sources"]):
            return {s: Path(saved["sources"][s]) for s in settings.sources}
    import pandas as pd

    from forecasting.evaluation.evaluate import baseline_models
    from forecasting.export import fit_and_export
    from forecasting.pipeline import read_scenario, risk_from_incidents, tensors_from_incidents
    from forecasting.space.net_geometry import read_net
    from forecasting.space.reference_risk import write_oracle_risk, write_uniform_risk
    from forecasting.space.zones import Zones
    from patrol_io.risk_tables import read_risk_table, table_path

    city = settings.cities[sdir.name]
    folder.mkdir(parents=True, exist_ok=True)
    inc = _incidents(sdir, city, held_out, folder, settings.seed)
    spec = read_scenario(sdir)
    tz = str(spec["timezone"])
    start, end = held_out[0], held_out[-1]
    fit_end = (pd.Timestamp(start) - pd.Timedelta(days=1)).date().isoformat()
    out = {s: folder / s for s in SOURCES}
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    risk_from_incidents(sdir, inc, fit_start=city.history_start, fit_end=fit_end,
                        window_start=start, window_end=end, out_dir=out["hour_of_week"])  # fmt: skip
    seconds["hour_of_week"] = time.perf_counter() - t
    edge_zone = table_path(out["hour_of_week"], "edge_zone")
    zones = Zones.load(out["hour_of_week"] / "zones.parquet")
    net = read_net(sdir / str(spec["net"]))
    tensor_path = tensors_from_incidents(inc, out=folder / "tensor.npz", start=city.history_start,
                                         end=end, scenario_dir=sdir)  # fmt: skip
    from forecasting.space.tensors import HourlyTensor

    tensor = HourlyTensor.load(tensor_path)
    for name in ("long_term", "stgcn"):
        if name not in settings.sources:
            continue
        if name == "stgcn":  # torch: loaded only where the ST-GCN is fitted
            from forecasting.models.configs import TrainConfig
            from forecasting.models.train import STGCNForecaster

            model: Any = STGCNForecaster(train=TrainConfig(epochs=settings.stgcn_epochs,
                                                           seed=settings.seed))  # fmt: skip
        else:
            model = next(m for m in baseline_models() if m.name == name)
        t = time.perf_counter()
        say(f"forecast {sdir.name}: fitting {name} on {city.history_start} .. {fit_end}")
        fit_and_export(model, tensor, start=start, end=end, edge_zone=edge_zone,
                       out_dir=out[name], fit_start=city.history_start,
                       checkpoint=out[name] / "stgcn.pt" if name == "stgcn" else None)  # fmt: skip
        _copy_table(edge_zone, out[name])
        seconds[name] = time.perf_counter() - t
    hw = read_risk_table("zone_risk", table_path(out["hour_of_week"], "zone_risk"))
    per_hour = float(hw.groupby("hour_start")["risk"].sum().mean())
    write_uniform_risk(net, zones, start=start, end=end, tz=tz, total_per_hour=per_hour,
                       out=out[UNIFORM])  # fmt: skip
    t = time.perf_counter()
    write_oracle_risk(net, zones, pd.read_parquet(inc), start=start, end=end, tz=tz,
                      out=out[ORACLE])  # fmt: skip
    seconds[ORACLE] = time.perf_counter() - t
    chosen = {s: str(out[s]) for s in settings.sources}
    from experiments.agent_runs import scenario_inputs
    from experiments.runinfo import write_run_info

    write_run_info(folder, config={"scenario": str(sdir), **dataclasses.asdict(settings),
                                   "held_out": held_out, "fit_end": fit_end},
                   seed=settings.seed, inputs=[*scenario_inputs(sdir), inc])  # fmt: skip
    done.write_text(json.dumps({"sources": chosen, "incidents": str(inc), "held_out": held_out,
                                "history_start": city.history_start, "fit_end": fit_end,
                                "seconds": seconds, "settings": dataclasses.asdict(settings)},
                               indent=2, default=str))  # fmt: skip
    return {s: out[s] for s in settings.sources}


def _copy_table(path: Path, folder: Path) -> None:
    """The shared ``edge_zone`` beside an exported forecast, so each folder is a whole set."""
    (folder / path.name).write_bytes(path.read_bytes())


def source_episode_set(base: Path, source: Path, oracle: Path, incidents: Path, out: Path) -> Path:
    """The sweep's saved shifts, steered by ``source``'s risk, scored by the oracle's, the
    shifts' incidents replayed: ``out`` (an episode_set.json)."""
    from agents.episodes import EpisodeSet

    episodes = EpisodeSet.load(base)
    episodes.env = {**episodes.env, "risk_dir": str(source), "score_risk_dir": str(oracle),
                    "incidents": "replay", "incidents_file": str(incidents)}  # fmt: skip
    if out.is_file() and EpisodeSet.load(out) != episodes:
        raise ValueError(f"{out} is another episode set than the sweep's {base}: remove it")
    episodes.save(out)
    return out


def best_learner(base: list[sweep.Unit], algos: tuple[str, ...]) -> str | None:
    """The algorithm whose evaluated seeds have the highest mean held-out reward in the sweep
    (the city's own risk); None until every seed's evaluation has finished."""
    import csv

    means = {}
    for algo in algos:
        runs = [u for u in base if not u.is_train and u.folder.name.startswith(f"{algo}-seed")]
        if not runs or any(u.finished() is None for u in runs):
            return None
        rewards = []
        for u in runs:
            with (u.folder / "episodes.csv").open(newline="") as fh:
                rewards += [float(r["reward"]) for r in csv.DictReader(fh)]
        means[algo] = sum(rewards) / len(rewards)
    return max(means, key=lambda a: means[a]) if means else None


def forecast_units(base: list[sweep.Unit], *, learner: str | None, sources: tuple[str, ...],
                   steer: tuple[str, ...], out: Path, prefix: str,
                   tag: str) -> list[tuple[str, sweep.Unit]]:  # fmt: skip
    """(source, unit): one evaluation per source of the steered heuristics and every trained
    run of ``learner`` on that source's episode set (``out/forecast-<tag>/<source>/``)."""
    evals = [u for u in base if not u.is_train]
    trained = [
        u for u in base if u.is_train and learner and u.folder.name.startswith(f"{learner}-seed")
    ]
    if not evals:
        return []
    argv = evals[0].argv
    n = int(argv[argv.index("--episodes") + 1])
    scenario = argv[argv.index("--scenario") + 1]
    runs = [f"{u.folder.name}={u.folder}" for u in trained]
    policies = [p / "policy.pt" for p in (u.folder for u in trained)]
    # a retrained run makes the unit stale: it is checked against the newest checkpoint
    newest = max(policies, key=lambda p: p.stat().st_mtime_ns if p.is_file() else 0, default=None)
    names = [*steer, *(u.folder.name for u in trained)]
    found = []
    for source in sources:
        where = out / f"forecast-{tag}" / source
        folder = where / "eval"
        unit_argv = ("agents", "evaluate", "--policy", *steer, *runs, "--scenario", scenario,
                     "--episode-set", str(where / "episode_set.json"), "--episodes", str(n),
                     "--seed", "0", "--out", str(folder))  # fmt: skip
        found.append((source, sweep.Unit(
            f"{prefix}forecast-{tag}/{source}/eval", folder, unit_argv,
            out / "logs" / f"forecast-{tag}-{source}.log",
            rows=frozenset((p, e) for p in names for e in range(n)), policy=newest)))  # fmt: skip
    return found
