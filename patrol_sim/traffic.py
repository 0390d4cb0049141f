"""Recorded background traffic for the env's ``replay`` mode (docs/environment.md).

A real city's full microsimulation costs SUMO most of a decision's wall time
(docs/benchmarks.md: 98 % on dc-downtown). ``replay`` records the background
traffic's effect on the patrol once — per edge and recording interval, SUMO
``edgeData`` over each shift, from a run of the scenario's own demand with the
env's settings — and replays it in a patrol-only simulation: at each interval
boundary every edge's speed limit becomes the speed its traffic moved at
(signals stay; queues do not). The patrol keeps SUMO's car-following model
on an empty road, so the scan speed cap, stops and fuel work as in ``micro``.

The recording lives in the scenario folder (``traffic/``) with the sha256 of
the inputs it came from; a missing, partial or stale recording is refused
with the command that makes a new one (:class:`TrafficRecordingError`).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import subprocess
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from patrol_io.shifts import SHIFTS, shift_window_s
from patrol_io.sumo_home import binary, sumo_env
from patrol_sim.scenario import Scenario, load_scenario
from patrol_sim.sumo_backend import episode_sumo_args

TRAFFIC_DIR = "traffic"
META_FILE = "recording.json"
SPEEDS_FILE = "edge_speeds.parquet"
RECORDING_VERSION = 1
# Nominal shift windows in seconds since local midnight (a DST day shifts SUMO's
# clock by an hour; replay indexes intervals from the shift's start, as micro's
# cold start does).
SHIFT_WINDOWS = {name: shift_window_s(name) for name in SHIFTS}
MIN_REPLAY_SPEED = 0.5  # m/s: a recorded standstill still lets the patrol creep through
MIN_SAMPLED_S = 30.0  # vehicle-seconds on an edge in an interval to count as its reference
STATS = ("speed", "sampledSeconds", "waitingTime", "entered", "timeLoss")


class TrafficRecordingError(ValueError):
    """A traffic recording is missing, stale or does not cover the episode."""


def record_command(scenario: Scenario) -> str:
    return f"patrol nets traffic --scenario {scenario.root}"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fd:
        for block in iter(lambda: fd.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def recording_inputs(sc: Scenario) -> dict[str, str]:
    """sha256 of every file the background traffic depends on, by path relative to the folder.

    The sumocfg, the net and the routes. The additional files (the patrol's vType
    and stations, display polygons) do not move background traffic and may be
    rewritten by the risk stage without making a recording stale.
    """
    files = [sc.sumocfg, sc.net, *sc.routes]
    return {str(p.relative_to(sc.root)): _sha256(p) for p in files}


def _sumo_version() -> str:
    out = subprocess.run(
        [binary("sumo"), "--version"], capture_output=True, text=True, env=sumo_env(), check=True
    )
    return out.stdout.splitlines()[0].strip()


def record_traffic(
    scenario: str | Path | Scenario,
    *,
    shifts: Sequence[str] = tuple(SHIFT_WINDOWS),
    period_s: int = 300,
    seed: int = 0,
    hours: float | None = None,
) -> Path:
    """Run the scenario's background traffic over each shift and store edge speeds.

    One SUMO run per shift, from the shift's start (the network starts empty, as
    in a ``micro`` episode) with the env's SUMO options, writing ``edgeData``
    every ``period_s``. ``hours`` records only the first hours of each shift (a
    city whose micro run takes hours): replay episodes then end there, truncated.
    Returns the recording's ``recording.json``.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    unknown = [s for s in shifts if s not in SHIFT_WINDOWS]
    if unknown or not shifts:
        msg = f"shifts must be among {list(SHIFT_WINDOWS)}, got {list(shifts)}"
        raise ValueError(msg)
    if period_s <= 0:
        msg = f"period_s must be > 0 seconds, got {period_s}"
        raise ValueError(msg)
    out = sc.root / TRAFFIC_DIR
    out.mkdir(exist_ok=True)
    frames, runs = [], {}
    for shift in shifts:
        begin, end = SHIFT_WINDOWS[shift]
        if hours is not None:
            if not 0 < hours * 3600 <= end - begin:
                msg = f"hours must be in (0, {(end - begin) / 3600:g}], got {hours}"
                raise ValueError(msg)
            end = begin + int(round(hours * 3600))
        if end > sc.demand_end_s:
            msg = f"{sc.root}: demand ends at {sc.demand_end_s} s, before the {shift} shift's end"
            raise ValueError(msg)
        xml_out = out / f"{shift}.edgedata.xml.gz"  # SUMO writes gzip by the name
        add = out / f"{shift}.edgedata.add.xml"
        add.write_text(
            "<additional>\n"
            f'    <edgeData id="replay_{shift}" period="{period_s}" file="{xml_out.resolve()}" '
            'excludeEmpty="true"/>\n'
            "</additional>\n"
        )
        additional = ",".join([*(str(p) for p in sc.additional), str(add)])
        args = [*episode_sumo_args(sc, begin=begin, end=end, seed=seed),
                "--additional-files", additional]  # fmt: skip
        t0 = time.perf_counter()
        done = subprocess.run(
            [binary("sumo"), *args], capture_output=True, text=True, env=sumo_env()
        )
        if done.returncode != 0:
            msg = f"{sc.sumocfg}: the {shift} recording run failed: {done.stderr.strip()[-2000:]}"
            raise RuntimeError(msg)
        runs[shift] = {"begin_s": begin, "end_s": end, "wall_s": round(time.perf_counter() - t0, 1)}
        df = read_edgedata(xml_out)
        df.insert(0, "shift", shift)
        df["offset_s"] = df["begin"] - begin
        frames.append(df)
    table = pd.concat(frames, ignore_index=True)
    old = _read_table(out / SPEEDS_FILE)
    if old is not None:  # keep the other shifts of an earlier recording of the same inputs
        old_meta = _read_meta(out / META_FILE)
        if old_meta and old_meta.get("inputs") == recording_inputs(sc) and \
                old_meta.get("period_s") == period_s and old_meta.get("seed") == seed:  # fmt: skip
            keep = old[~old["shift"].isin(list(shifts))]
            table = pd.concat([keep, table], ignore_index=True)
            runs = {k: v for k, v in old_meta["shifts"].items() if k not in runs} | runs
    table.to_parquet(out / SPEEDS_FILE, index=False)
    meta = {
        "version": RECORDING_VERSION,
        "scenario": sc.name,
        "period_s": period_s,
        "seed": seed,
        "sumo": _sumo_version(),
        "sim": {k: sc.sim.get(k) for k in ("step_length", "time_to_teleport")},
        "shifts": dict(sorted(runs.items())),
        "inputs": recording_inputs(sc),
    }
    (out / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    return out / META_FILE


def read_edgedata(path: Path) -> pd.DataFrame:
    """One row per (interval, edge) of a SUMO edgeData file: begin, edge_id and STATS."""
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rb") as fd:
        return _edgedata_frame(fd)


def _edgedata_frame(fd: Any) -> pd.DataFrame:
    rows: list[dict[str, Any]] = []
    begin = 0.0
    for _, el in ET.iterparse(fd, events=("start",)):
        if el.tag == "interval":
            begin = float(el.get("begin", "0"))
        elif el.tag == "edge":
            row: dict[str, Any] = {"begin": begin, "edge_id": el.get("id")}
            for k in STATS:
                v = el.get(k)
                row[k] = float(v) if v is not None else np.nan
            rows.append(row)
    cols = ["begin", "edge_id", *STATS]
    return pd.DataFrame(rows, columns=cols)


def _read_table(path: Path) -> pd.DataFrame | None:
    return pd.read_parquet(path) if path.exists() else None


def _read_meta(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None


def congestion_factor(table: pd.DataFrame) -> np.ndarray:
    """Per row: the traffic's moving speed ÷ the edge's uncongested moving speed, in (0, 1].

    *Moving* speed is distance over the time vehicles were not halted: the
    patrol-only simulation keeps the signals, which add their red time by
    themselves. *Uncongested* is the edge's 90th percentile of moving speed over
    every interval of ``table`` (the replay passes one shift's, quiet hours
    included, so that a shift replays the same whichever others are recorded
    beside it): the patrol brakes for turns
    and accelerates out of junctions by itself in the replay, so the factor
    carries only what other vehicles cost it.
    """
    moving_s = (table["sampledSeconds"] - table["waitingTime"]).to_numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(moving_s > 0, table["speed"] * table["sampledSeconds"] / moving_s, 0.0)
    enough = table["sampledSeconds"].to_numpy() >= MIN_SAMPLED_S
    edges = table["edge_id"].to_numpy()
    ref_of = pd.Series(np.where(enough, v, np.nan)).groupby(edges).quantile(0.9)
    ref = ref_of.reindex(edges).to_numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(ref > 0, v / ref, 1.0)
    return np.clip(np.nan_to_num(f, nan=1.0), 0.0, 1.0)


def read_recording(sc: Scenario) -> tuple[dict[str, Any], pd.DataFrame]:
    """The scenario's recording (its metadata and speeds table); refuse a missing or stale one."""
    folder = sc.root / TRAFFIC_DIR
    meta = _read_meta(folder / META_FILE)
    table = _read_table(folder / SPEEDS_FILE)
    if meta is None or table is None:
        msg = (
            f"{folder}: no traffic recording for traffic='replay'; "
            f"record one with `{record_command(sc)}`"
        )
        raise TrafficRecordingError(msg)
    now = recording_inputs(sc)
    changed = sorted(k for k in now.keys() | meta["inputs"].keys()
                     if now.get(k) != meta["inputs"].get(k))  # fmt: skip
    if changed:
        msg = (
            f"{folder / META_FILE}: the traffic recording is stale: {', '.join(changed)} "
            f"changed since it was recorded; record it again with `{record_command(sc)}`"
        )
        raise TrafficRecordingError(msg)
    return meta, table


def check_shift(meta: dict[str, Any], shift: str) -> None:
    """Refuse a recording that lacks ``shift``."""
    runs = meta["shifts"]
    if shift not in runs:
        msg = (
            f"{meta['scenario']}: the traffic recording has shifts {sorted(runs)}, "
            f"not {shift}; record it with `patrol nets traffic --scenario ... --shift {shift}`"
        )
        raise TrafficRecordingError(msg)


class SpeedReplay:
    """Edge speed limits per recording interval of a shift, set in SUMO at the boundaries."""

    def __init__(
        self, meta: dict[str, Any], table: pd.DataFrame, edge_ids: Sequence[str],
        free_speed: np.ndarray,
    ) -> None:  # fmt: skip
        self.meta = meta
        self.period_s = float(meta["period_s"])
        self.edge_ids = list(edge_ids)
        self.free_speed = np.asarray(free_speed, dtype=float)
        self._table = table
        self._by_shift: dict[str, np.ndarray] = {}

    @classmethod
    def load(cls, sc: Scenario, edge_ids: Sequence[str], free_speed: np.ndarray) -> SpeedReplay:
        """Read the scenario's recording; refuse a missing or stale one."""
        meta, table = read_recording(sc)
        return cls(meta, table, edge_ids, free_speed)

    def recorded_s(self, shift: str) -> float:
        """Seconds of ``shift`` the recording covers (its whole length unless recorded with hours)."""
        run = self.meta["shifts"][shift]
        return float(run["end_s"] - run["begin_s"])

    def shift_speeds(self, shift: str) -> np.ndarray:
        """[intervals, E] speed limits (m/s) of ``shift``; the edge's own where none was recorded.

        The same recording serves every date: the demand has one daily profile.
        """
        if shift in self._by_shift:
            return self._by_shift[shift]
        check_shift(self.meta, shift)
        runs = self.meta["shifts"]
        n = max(int(np.ceil((runs[shift]["end_s"] - runs[shift]["begin_s"]) / self.period_s)), 1)
        speeds = np.tile(self.free_speed, (n, 1))
        rows = self._table[self._table["shift"] == shift]
        col = {e: i for i, e in enumerate(self.edge_ids)}
        j = rows["edge_id"].map(col)
        ok = j.notna().to_numpy()
        j = j[ok].astype(int).to_numpy()
        k = (rows["offset_s"].to_numpy()[ok] // self.period_s).astype(int)
        # the shift's own intervals only: its replay does not move when another shift is
        # recorded beside it (the cities bench adds a DAY hour to EVENING-only recordings)
        factor = congestion_factor(rows)[ok]
        v = np.maximum(factor * self.free_speed[j], MIN_REPLAY_SPEED)
        speeds[k, j] = v
        self._by_shift[shift] = speeds
        return speeds
