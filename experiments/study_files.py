"""The files of one experiment's folder, ``RUNS_DIR/experiments/<name>/``: what
``patrol experiments run`` writes and ``patrol experiments report`` reads.

One home for the layout, so the runner and the report never re-implement each
other's reader (docs/experiments.md). Figures are a function of the CSVs: the
report can redraw every one from them.

- ``run.json`` / ``config.yaml``: provenance (``experiments.runinfo.write_run_info``).
- ``summary.json``: :class:`Summary` (title, budget, seeds, dates, traffic,
  the command that reproduces it, its tables, figures, maps and the study's claims).
- ``curves.csv`` (:data:`CURVE_COLUMNS`): reward per training shift of every trained run.
- ``episodes.csv`` (:data:`EPISODE_KEYS` + the evaluation columns of
  ``experiments.patrol_runs.EPISODE_COLUMNS``): one row per evaluated (policy, episode).
- ``fairness.csv`` (:data:`FAIRNESS_COLUMNS`): patrol time and crime per zone per
  evaluated episode; ``gpi.csv`` (:data:`GPI_COLUMNS`): the Gini policing index's readings
  per episode (``experiments.study_fairness``).
- ``table.md`` / ``table.csv``: the experiment's result table.
- ``edges.csv`` (:data:`EDGE_COLUMNS`), ``paths.csv`` (:data:`PATH_COLUMNS`),
  ``incidents.csv`` (:data:`INCIDENT_COLUMNS`): one evaluated shift per (scenario,
  policy, run seed) drawn on the map — the roads with their risk, the patrol's path,
  the held-out incidents and whether each was intercepted
  (``experiments.episode_record.record_episode`` writes them from the env).
- ``zone_hours.csv`` (:data:`ZONE_HOUR_COLUMNS`): the risk table's mean risk per
  zone and hour of day (``experiments.episode_record.record_zone_hours``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from typing import Any, Literal

EXPERIMENTS_SUBDIR = "experiments"
REPORT_SUBDIR = "report"
SUMMARY_FILE = "summary.json"
CURVES_FILE = "curves.csv"
EPISODES_FILE = "episodes.csv"
FAIRNESS_FILE = "fairness.csv"

# one row per (trained run, training shift): the learning curve's points
CURVE_COLUMNS = ["scenario", "policy", "algo", "seed", "shift", "reward"]
# what tells the evaluation rows of one experiment apart, before the episode's metrics:
# the city it was trained on and the one it is evaluated on, the traffic mode of the
# evaluation, the telemetry noise level (the factor of TelemetryConfig.scaled: 1 = the default
# telemetry every agent trains with, not noiseless) and the source of the risk it saw
# ("scenario": the scenario's own risk tables)
EPISODE_KEYS = ["trained_on", "scenario", "traffic", "noise", "forecaster", "algo", "run_seed"]
GPI_FILE = "gpi.csv"
# one row per (scenario, zone layer, policy, run seed, episode, zone): the patrol's seconds in
# the zone and the evaluated shifts' crime there (pooled over the shifts), each as a share;
# low_income: True/False on an income layer (DC block groups, Seattle tracts), "" elsewhere
FAIRNESS_COLUMNS = [
    "scenario", "policy", "algo", "run_seed", "episode", "zone_kind", "zone_id", "patrol_s",
    "patrol_share", "crime", "crime_share", "low_income",
]  # fmt: skip
# one row per (scenario, zone layer, policy, run seed, episode): the GPI's readings
# (experiments.study_fairness.GPI_MEASURES) and, on an income layer, the patrol share minus
# the crime share in its low-income zones; crime_from: "incidents" (the evaluated shifts')
# or "risk" (the scenario's edge risk, where the shifts hold no incident)
GPI_COLUMNS = [
    "scenario", "policy", "algo", "run_seed", "episode", "zone_kind", "crime_from", "gpi_lorenz",
    "gini_zones", "gini_edges", "low_income_gap",
]  # fmt: skip

# the map of one evaluated shift: roads (shape: "x y;x y;…" in the net's metres), the
# patrol's path sampled in time (t_h: hours into the shift) and the shift's incidents
EDGES_FILE = "edges.csv"
PATHS_FILE = "paths.csv"
INCIDENTS_FILE = "incidents.csv"
ZONE_HOURS_FILE = "zone_hours.csv"
EDGE_COLUMNS = ["scenario", "edge_id", "risk", "shape"]
PATH_COLUMNS = ["scenario", "policy", "run_seed", "date", "t_h", "x", "y"]
INCIDENT_COLUMNS = ["scenario", "policy", "run_seed", "date", "t_h", "x", "y", "intercepted"]
# mean risk per zone and local hour of day (0–23) over the scenario's risk window
ZONE_HOUR_COLUMNS = ["scenario", "zone_id", "hour", "risk"]

Verdict = Literal["agrees", "disagrees", "not comparable"]
VERDICTS: tuple[str, ...] = ("agrees", "disagrees", "not comparable")


class SummaryError(ValueError):
    """An experiment folder's summary.json that is missing or malformed."""


@dataclasses.dataclass
class Figure:
    """A picture (PNG) or an interactive map (self-contained HTML) in the folder."""

    path: str  # relative to the experiment folder
    caption: str


@dataclasses.dataclass
class Claim:
    """One of the study's claims beside what this experiment measured."""

    claim: str  # what the study says, in words
    study: str  # the study's figure, as it reports it
    measured: str  # ours, with its CI
    verdict: Verdict


@dataclasses.dataclass
class Summary:
    experiment: str
    title: str
    budget: str  # "quick" | "paper" | a named budget of the config
    command: str  # the command line that reproduces the folder
    seeds: list[int]
    scenarios: list[str]
    dates: dict[str, Any]  # {"train": [start, end], "eval": [dates…]} per scenario
    traffic: dict[str, str]  # {"train": mode, "eval": mode}
    wall_s: float
    tables: list[str] = dataclasses.field(default_factory=list)  # relative .md paths
    figures: list[Figure] = dataclasses.field(default_factory=list)
    maps: list[Figure] = dataclasses.field(default_factory=list)
    claims: list[Claim] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)


def experiment_dir(runs_dir: str | Path, name: str) -> Path:
    return Path(runs_dir) / EXPERIMENTS_SUBDIR / name


def write_summary(folder: str | Path, summary: Summary) -> Path:
    for c in summary.claims:
        if c.verdict not in VERDICTS:
            msg = f"claim {c.claim!r}: verdict {c.verdict!r} is not one of {VERDICTS}"
            raise SummaryError(msg)
    path = Path(folder) / SUMMARY_FILE
    path.write_text(json.dumps(dataclasses.asdict(summary), indent=2, default=str))
    return path


def read_summary(folder: str | Path) -> Summary:
    path = Path(folder) / SUMMARY_FILE
    if not path.is_file():
        msg = f"{path}: no summary; run `patrol experiments run {Path(folder).name}` first"
        raise SummaryError(msg)
    try:
        raw = json.loads(path.read_text())
        raw["figures"] = [Figure(**f) for f in raw.get("figures", [])]
        raw["maps"] = [Figure(**f) for f in raw.get("maps", [])]
        raw["claims"] = [Claim(**c) for c in raw.get("claims", [])]
        return Summary(**raw)
    except (json.JSONDecodeError, TypeError) as exc:
        msg = f"{path}: not a summary written by `patrol experiments run` ({exc}); rerun it"
        raise SummaryError(msg) from exc


def write_rows(path: str | Path, columns: list[str], rows: list[dict[str, Any]]) -> Path:
    """Append ``rows`` to one of the folder's CSVs (header on creation), in ``columns`` order.

    A row missing a column is an error naming the file and the column, so a CSV
    the figures read never has a silently empty field.
    """
    path = Path(path)
    for r in rows:
        missing = [c for c in columns if c not in r]
        if missing:
            msg = f"{path}: a row lacks column(s) {missing}; it has {sorted(r)}"
            raise SummaryError(msg)
    new = not path.is_file() or path.stat().st_size == 0
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerows(rows)
    return path


def read_rows(folder: str | Path, name: str) -> Any:
    """One of the folder's CSVs as a DataFrame; None where it is absent or has no rows."""
    import pandas as pd

    path = Path(folder) / name
    if not path.is_file() or path.stat().st_size == 0:
        return None
    df = pd.read_csv(path)
    return df if not df.empty else None
