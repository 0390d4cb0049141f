"""`runs/bench/cities.json`: the real cities per traffic mode, and what replay gives up.

- decisions_per_s.<city>.<mode>: ``PatrolEnv`` stepping a seeded random
  driving policy (direction slots only, as the nets bench) for a fixed number
  of decisions of the DAY shift, after reset; modes micro, replay, none;
  median of 3 repeats, interleaved. dc_replay_vs_micro and dc_replay_vs_none
  are ratios of those medians.
- Fidelity, on paired episodes (same seed: same date, start and SUMO seed):
  a random driving policy in ``micro`` for a window of the shift, then the
  same path driven in ``replay`` (a policy that takes the next edge of the
  micro path at each decision). Per traversed edge (entry to entry), the
  relative error of replay's travel time against micro's: median and 90th
  percentile; the whole path's travel time; litres per km in each mode.
- Ranking: the baseline heuristics' mean reward over the same seeds in both
  modes (shortened episodes on the real cities), and whether the order agrees.
- dc-downtown's demand: the recipe's scale and its GEH < 5 share (count_fit), against
  the scaled targets and against the unscaled counts (the issue's yardstick).
- dc_micro_vs_synthetic_micro: dc-downtown's micro decisions/s over the synthetic
  city's, both from this run's interleaved repeats.
- dc-city (8 600 junctions): decisions/s, the env's start and the peak resident memory
  of a process that holds one env, in ``DC_CITY_MODE``; each repeat in a fresh process.

Scenarios without a DAY recording get one first (`patrol nets traffic`, DAY shift), beside
the shifts already recorded (the experiments' EVENING ones).
"""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.baselines import make_policy
from experiments.bench._common import BenchResult
from experiments.bench.nets_bench import DATES, _uniform_risk
from patrol_io.scenario_file import is_built
from patrol_sim.env import PatrolEnv
from patrol_sim.scenario import load_scenario
from patrol_sim.traffic import TrafficRecordingError, check_shift, read_recording, record_traffic
from sumo_nets.recipes import build_scenario

CITIES = ("seattle-downtown", "dc-downtown")
MODES = ("micro", "replay", "none")
DECISIONS = 60
REPEATS = 3
# Fidelity: paired episodes per city and the simulated window each drives.
PAIRS = int(os.environ.get("PATROL_BENCH_PAIRS", "20"))
WINDOW_S = {"synthetic": 3600.0, "seattle-downtown": 1800.0, "dc-downtown": 1200.0}
RANK_POLICIES = ("greedy", "idleness", "fixed-loop", "random")
RANK_SEEDS = int(os.environ.get("PATROL_BENCH_RANK_SEEDS", "3"))
# dc-city runs in the fastest mode that keeps the patrol's travel times: replay (edge
# travel-time error against micro 6-8 % on the other three cities, path error half of
# none's, at none's speed); its micro is ~2.6 decisions/s (docs/benchmarks.md).
BIG_CITY = "dc-city"
DC_CITY_MODE = "replay"
RANK_WINDOW_S = {"synthetic": None, "seattle-downtown": 3600.0, "dc-downtown": 1800.0}
# Hours of the DAY shift a missing recording covers: the real cities' windows fit in
# the first hour (a whole DC shift in micro takes over 90 minutes of wall time).
RECORD_HOURS = {"synthetic": None, "seattle-downtown": 1.0, "dc-downtown": 1.0, "dc-city": 1.0}


def _env(folder: Path, name: str, mode: str) -> PatrolEnv:
    return PatrolEnv(
        folder, dates=[DATES[name]], shift="DAY", incidents="none", k_slots=8, traffic=mode
    )


def _drive(rng: np.random.Generator, obs: dict[str, np.ndarray], k: int) -> int:
    valid = np.flatnonzero(obs["action_mask"])
    drive = valid[valid // 2 < k]
    return int(rng.choice(drive if drive.size else valid))


def decisions_per_s(env: PatrolEnv, *, seed: int, n: int = DECISIONS) -> float:
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    t0 = time.perf_counter()
    steps = 0
    for _ in range(n):
        obs, _, term, trunc, _ = env.step(_drive(rng, obs, env.K))
        steps += 1
        if term or trunc:
            break
    return steps / (time.perf_counter() - t0)


def speed_in_own_process(folder: Path, name: str, mode: str, seed: int) -> dict[str, float]:
    """decisions/s of one env in this process, its start and this process's peak RSS.

    Run in a fresh (spawned) process, so the peak resident memory is one env's: the
    net in sumolib's Python objects and libsumo's simulation.
    """
    import resource

    t0 = time.perf_counter()
    env = _env(folder, name, mode)
    start_s = time.perf_counter() - t0
    try:
        dps = decisions_per_s(env, seed=seed)
    finally:
        env.close()
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return {"decisions_per_s": dps, "start_s": start_s, "peak_rss_mb": rss_kb / 1024}


def big_city(res: BenchResult, folder: Path, name: str, mode: str) -> None:
    """``name``'s decisions/s, env start and peak RSS per process, REPEATS fresh processes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    runs = []
    for seed in range(REPEATS):
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
            runs.append(pool.submit(speed_in_own_process, folder, name, mode, seed).result())
    for key, unit in (("decisions_per_s", "1/s"), ("start_s", "s"), ("peak_rss_mb", "MiB")):
        vals = [r[key] for r in runs]
        res.add(f"{key}.{name}.{mode}", statistics.median(vals), unit, repeats=vals)


def _entries(env: PatrolEnv) -> tuple[list[float], list[int]]:
    return [t for t, _ in env.visits], [j for _, j in env.visits]


def micro_path(env: PatrolEnv, *, seed: int, window_s: float) -> dict[str, Any]:
    """A random driving path in ``micro`` for ``window_s``: edge entries, fuel, teleports."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    t_stop = env.t0 + window_s
    while env.t < t_stop:
        obs, _, term, trunc, _ = env.step(_drive(rng, obs, env.K))
        if term or trunc:
            break
    t, path = _entries(env)
    return {
        "t": t,
        "path": path,
        "clean": env.stats["teleports"] == 0 and env.stats["reinsertions"] == 0,
        "l_per_km": env.stats["fuel_l"] / env.stats["km"] if env.stats["km"] > 0 else np.nan,
    }


def follow_path(env: PatrolEnv, *, seed: int, path: list[int]) -> dict[str, Any]:
    """The same episode (seed) driving ``path``: at each decision, the exit to its next edge."""
    env.reset(seed=seed)
    i = 0  # index in path of the edge the patrol is on
    while True:
        cur = env.visits[-1][1]
        while i < len(path) and path[i] != cur:
            i += 1
        exits = env.exits()
        if i >= len(path) - 1 or path[i + 1] not in exits:
            break  # the path's end, or it left through a reinsertion
        _, _, term, trunc, _ = env.step(2 * exits.index(path[i + 1]))
        if term or trunc:
            break
    t, driven = _entries(env)
    return {
        "t": t,
        "path": driven,
        "l_per_km": env.stats["fuel_l"] / env.stats["km"] if env.stats["km"] > 0 else np.nan,
    }


def fidelity(
    folder: Path, name: str, *, pairs: int = PAIRS, modes: tuple[str, ...] = ("replay", "none")
) -> dict[str, dict[str, float]]:
    """Travel-time errors of each of ``modes`` against micro over ``pairs`` paired episodes.

    libsumo is one simulation per process: the micro episodes run first, then each mode.
    ``none`` (no traffic at all) is the yardstick of what replay's recording adds.
    """
    micro = _env(folder, name, "micro")
    try:
        mic = [micro_path(micro, seed=s, window_s=WINDOW_S[name]) for s in range(pairs)]
    finally:
        micro.close()
    return {mode: _compare(mic, _follow_all(folder, name, mode, mic)) for mode in modes}


def _follow_all(folder: Path, name: str, mode: str, mic: list[dict[str, Any]]) -> list[dict]:
    env = _env(folder, name, mode)
    try:
        return [follow_path(env, seed=s, path=m["path"]) for s, m in enumerate(mic)]
    finally:
        env.close()


def _compare(mic: list[dict[str, Any]], rep: list[dict[str, Any]]) -> dict[str, float]:
    errs: list[float] = []
    bias: list[float] = []
    path_errs: list[float] = []
    for m, r in zip(mic, rep, strict=True):
        n = 0  # the common prefix: the same edges in the same order
        while n < min(len(m["path"]), len(r["path"])) and m["path"][n] == r["path"][n]:
            n += 1
        tm, tr = np.diff(np.asarray(m["t"][:n])), np.diff(np.asarray(r["t"][:n]))
        ok = tm > 0
        rel = (tr[ok] - tm[ok]) / tm[ok]
        errs.extend(np.abs(rel).tolist())
        bias.extend(rel.tolist())
        if tm.sum() > 0:
            path_errs.append(abs(tr.sum() - tm.sum()) / tm.sum())
    e = np.asarray(errs)
    return {
        "edges": float(e.size),
        "edge_tt_rel_err_median": float(np.median(e)),
        "edge_tt_rel_err_p90": float(np.quantile(e, 0.9)),
        "edge_tt_rel_bias_median": float(np.median(bias)),
        "path_tt_rel_err_median": float(np.median(path_errs)),
        # over the pairs driven whole: after a reinsertion replay stops following the path
        "l_per_km_micro": float(
            np.nanmedian([m["l_per_km"] for m in mic if m["clean"]] or [np.nan])
        ),
        "l_per_km": float(
            np.nanmedian(
                [r["l_per_km"] for m, r in zip(mic, rep, strict=True) if m["clean"]] or [np.nan]
            )
        ),
        "pairs_without_teleport": float(sum(m["clean"] for m in mic)),
    }


def ranking(
    folder: Path,
    name: str,
    *,
    seeds: int = RANK_SEEDS,
    modes: tuple[str, ...] = ("micro", "replay"),
) -> dict[str, dict[str, float]]:
    """Mean reward of each baseline heuristic per mode, over the same seeded episodes.

    On the real cities the episodes stop after ``RANK_WINDOW_S`` (a micro shift of
    dc-downtown is minutes of wall time per policy and seed).
    """
    window = RANK_WINDOW_S[name]
    out: dict[str, dict[str, float]] = {}
    for mode in modes:
        env = _env(folder, name, mode)
        try:
            out[mode] = {}
            for pname in RANK_POLICIES:
                total = 0.0
                for seed in range(seeds):
                    policy = make_policy(pname, seed=seed)
                    obs, _ = env.reset(seed=seed)
                    policy.reset(env)
                    t_stop = env.t_end if window is None else env.t0 + window
                    reward = 0.0
                    while env.t < t_stop:
                        obs, r, term, trunc, _ = env.step(policy.act(obs, env))
                        reward += r
                        if term or trunc:
                            break
                    total += reward
                out[mode][pname] = total / seeds
        finally:
            env.close()
    return out


def _order(rewards: dict[str, float]) -> list[str]:
    return sorted(rewards, key=lambda p: -rewards[p])


def _ensure(name: str, build: Path, data: Path | None) -> Path:
    folder = build / "scenarios" / name
    if not is_built(folder):
        build_scenario(name, build=build, data=data, seed=0)
    _uniform_risk(folder, DATES[name])
    try:  # the bench drives DAY: a recording of other shifts only gets DAY recorded beside them
        meta, _ = read_recording(load_scenario(folder))
        check_shift(meta, "DAY")
    except TrafficRecordingError:
        record_traffic(folder, shifts=["DAY"], hours=RECORD_HOURS[name])
    return folder


def run(*, runs_dir: str | Path, data_dir: str | Path | None, build: str | Path = "build") -> Path:
    from experiments.paths import data_dir as resolve_data

    data = resolve_data(data_dir)
    res = BenchResult("cities")
    names = ["synthetic", *(CITIES if data is not None else ())]
    folders = {n: _ensure(n, Path(build), data) for n in names}
    speeds: dict[tuple[str, str], list[float]] = {(n, m): [] for n in names for m in MODES}
    for rep in range(REPEATS):  # interleaved: drift in the machine's load hits all alike
        for (name, mode), vals in speeds.items():
            env = _env(folders[name], name, mode)
            try:
                vals.append(decisions_per_s(env, seed=rep))
            finally:
                env.close()
    med = {k: statistics.median(v) for k, v in speeds.items()}
    for (name, mode), vals in speeds.items():
        res.add(f"decisions_per_s.{name}.{mode}", med[name, mode], "1/s", repeats=vals)
    if "dc-downtown" in folders:  # issue 21's yardstick, from the same interleaved repeats
        res.add("dc_micro_vs_synthetic_micro",
                med["dc-downtown", "micro"] / med["synthetic", "micro"], "ratio",
                target=">= 0.05")  # fmt: skip
    if data is not None:
        big_city(res, _ensure(BIG_CITY, Path(build), data), BIG_CITY, DC_CITY_MODE)
    res.write(runs_dir)  # the speeds, kept should the fidelity episodes be cut short
    for name in names:
        key = "dc" if name == "dc-downtown" else name
        targets = {"dc": (">= 25", ">= 0.7")}.get(key, (None, None))
        res.add(f"{key}_replay_vs_micro", med[name, "replay"] / med[name, "micro"], "ratio",
                target=targets[0])  # fmt: skip
        res.add(f"{key}_replay_vs_none", med[name, "replay"] / med[name, "none"], "ratio",
                target=targets[1])  # fmt: skip
        for mode, fid in fidelity(folders[name], name).items():
            for k, v in fid.items():
                target = "<= 0.15" if (k == "edge_tt_rel_err_median" and mode == "replay") else None
                res.add(
                    f"fidelity.{name}.{mode}.{k}", v, "ratio" if "err" in k else "", target=target
                )
        ranks = ranking(folders[name], name)
        for mode, rewards in ranks.items():
            for pname, r in rewards.items():
                res.add(f"ranking.{name}.{mode}.{pname}", r, "reward")
        same = _order(ranks["micro"]) == _order(ranks["replay"])
        res.add(f"ranking_identical.{name}", float(same), "bool", target=">= 1")
    if "dc-downtown" in folders:
        fit = json.loads((folders["dc-downtown"] / "count_fit.json").read_text())
        res.add("dc_demand_scale", fit["scale"], "share of AADT")
        # against the scaled targets the routes were fitted to, and against the counts
        res.add("dc_geh_lt5_share_scaled_targets", fit["geh_lt5_share"], "share")
        unscaled = fit.get("vs_unscaled_counts", fit if fit["scale"] == 1.0 else None)
        if unscaled is not None:
            res.add("dc_geh_lt5_share", unscaled["geh_lt5_share"], "share", target=">= 0.85")
    return res.write(runs_dir)
