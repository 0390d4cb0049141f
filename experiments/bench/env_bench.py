"""`runs/bench/env.json`: what the environment costs over raw SUMO, and how it scales.

- env_vs_raw_sumo: wall of the env driving the patrol through a whole shift
  (reset included) ÷ wall of plain `sumo` running the same scenario for the
  same simulated time, with the patrol on a fixed route (the edges the env
  drove) — the floor. Synthetic city with background traffic.
- libsumo_vs_traci: decisions/s without background traffic (control overhead alone).
- reset_share: reset wall ÷ one shift episode's wall.
- parallel_2_vs_inprocess: decisions/s of 2 worker processes (kept busy
  asynchronously) ÷ one env in the main process, with background traffic.
  TorchRL's ParallelEnv over the TorchRL env is measured beside it.
Each ratio is the median of 3 repeats measured within this run.
"""

from __future__ import annotations

import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from agents.baselines import GreedyRiskPolicy
from experiments.bench._common import BenchResult
from patrol_io.sumo_home import binary, sumo_env
from patrol_sim.env import PATROL_ID, PatrolEnv
from patrol_sim.parallel import EnvFactory, ProcessVectorEnv
from sumo_nets.recipes import build_scenario

REPEATS = 3


def _episode(env: PatrolEnv, seed: int) -> tuple[float, float, int, list[str]]:
    """(reset wall, whole-episode wall, decisions, edges driven) for a greedy shift."""
    pol = GreedyRiskPolicy()
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed, options={"date": env.dates[0].isoformat()})
    t_reset = time.perf_counter() - t0
    n = 0
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(pol.act(obs, env))
        done = term or trunc
        n += 1
    wall = time.perf_counter() - t0
    edges = [env.road.ids[j] for _, j in env.visits]
    return t_reset, wall, n, edges


def _raw_sumo(env: PatrolEnv, edges: list[str], seed: int) -> float:
    """Plain sumo over the same scenario and simulated time, patrol on a fixed route."""
    sc = env.scenario
    with tempfile.TemporaryDirectory() as tmp:
        route = Path(tmp) / "patrol_fixed.rou.xml"
        route.write_text(
            "<routes>\n"
            f'  <vehicle id="{PATROL_ID}" type="{sc.patrol.vtype}" depart="{int(env.t0)}" '
            'departLane="best" departSpeed="0">\n'
            f'    <route edges="{" ".join(edges)}"/>\n'
            "  </vehicle>\n</routes>\n"
        )
        routes = ",".join([*(str(r) for r in sc.routes), str(route)])
        cmd = [
            binary("sumo"), "-c", str(sc.sumocfg), "--route-files", routes,
            "--begin", str(int(env.t0)), "--end", str(int(env.t_end)),
            "--seed", str(seed), "--no-step-log", "true", "--no-warnings", "true",
            "--duration-log.disable", "true", "--ignore-route-errors", "true",
        ]  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=sumo_env())
        return time.perf_counter() - t0


def _drive(rng: np.random.Generator, obs: dict) -> int:
    """A random exit (no dwell: a dwell is 5 simulated minutes of one decision)."""
    mask = np.asarray(obs["action_mask"], dtype=bool).copy()
    mask[-2:] = False
    return int(rng.choice(np.flatnonzero(mask)))


def _decisions_per_s(env: PatrolEnv, n: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(n):
        obs, _, term, trunc, _ = env.step(_drive(rng, obs))
        if term or trunc:
            obs, _ = env.reset()
    return n / (time.perf_counter() - t0)


def _parallel_decisions_per_s(scenario: str, n: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    with ProcessVectorEnv(EnvFactory(scenario), 2) as venv:
        obs = [o for o, _ in venv.reset(seeds=[seed, seed + 1])]
        t0 = time.perf_counter()
        for i in range(2):
            venv.send(i, _drive(rng, obs[i]))
        done = 0
        while done < n:
            for i, (o, *_rest) in venv.poll():
                done += 1
                venv.send(i, _drive(rng, o))
        rate = done / (time.perf_counter() - t0)
        while any(venv._busy):
            venv.poll()
    return rate


def _torchrl_parallel_decisions_per_s(scenario: str, n: int) -> tuple[float, float]:
    """(TorchRL env in-process, TorchRL ParallelEnv with 2 workers) decisions/s, same policy."""
    import torch
    from torchrl.envs import ParallelEnv

    from patrol_sim.torchrl_env import TorchPatrolEnv

    gen = torch.Generator().manual_seed(0)

    def drive(td):  # noqa: ANN001, ANN202 - a random exit, as _drive
        mask = td["action_mask"].clone()
        mask[..., -2:] = False
        td["action"] = torch.multinomial(mask.float(), 1, generator=gen).squeeze(-1)
        return td

    single = TorchPatrolEnv(scenario)
    single.set_seed(0)
    single.reset()
    t0 = time.perf_counter()
    single.rollout(n, policy=drive, break_when_any_done=False)
    rate1 = n / (time.perf_counter() - t0)
    single.close()
    par = ParallelEnv(2, _TorchFactory(scenario))
    par.set_seed(0)
    par.reset()
    t0 = time.perf_counter()
    par.rollout(n // 2, policy=drive, break_when_any_done=False)
    rate2 = n / (time.perf_counter() - t0)
    par.close()
    return rate1, rate2


class _TorchFactory:
    def __init__(self, scenario: str) -> None:
        self.scenario = scenario

    def __call__(self):  # noqa: ANN204
        from patrol_sim.torchrl_env import TorchPatrolEnv

        return TorchPatrolEnv(self.scenario)


def run(
    *, runs_dir: str | Path, data_dir: str | Path | None = None, build: str | Path = "build"
) -> Path:
    res = BenchResult("env")
    sdir = Path(build) / "scenarios" / "synthetic"
    if not (sdir / "scenario.yaml").exists():
        build_scenario("synthetic", build=build, seed=0)
    scenario = str(sdir)

    env = PatrolEnv(scenario)
    _episode(env, seed=99)  # warm-up: first start, page cache, allocator
    ratios, resets, dps = [], [], []
    for k in range(REPEATS):
        t_reset, wall, n, edges = _episode(env, seed=k)
        raw = _raw_sumo(env, edges, seed=env.sumo_seed)
        ratios.append(wall / raw)
        resets.append(t_reset / wall)
        dps.append(n / wall)
    env.close()
    res.add("env_vs_raw_sumo", statistics.median(ratios), "ratio", target="<= 1.25", repeats=ratios)
    res.add("reset_share", statistics.median(resets), "ratio", target="<= 0.05", repeats=resets)
    res.add("env_decisions_per_s_traffic", statistics.median(dps), "decisions/s", repeats=dps)

    lib = PatrolEnv(scenario, background_traffic=False)
    tra = PatrolEnv(scenario, background_traffic=False, backend="traci")
    lr, tr = [], []
    for k in range(REPEATS):
        lr.append(_decisions_per_s(lib, 400, seed=k))
        tr.append(_decisions_per_s(tra, 400, seed=k))
    lib.close()
    tra.close()
    ratio = [a / b for a, b in zip(lr, tr, strict=True)]
    res.add("libsumo_vs_traci", statistics.median(ratio), "ratio", target=">= 5", repeats=ratio)
    res.add("libsumo_decisions_per_s", statistics.median(lr), "decisions/s", repeats=lr)
    res.add("traci_decisions_per_s", statistics.median(tr), "decisions/s", repeats=tr)

    inproc, par = [], []
    for k in range(REPEATS):
        e = PatrolEnv(scenario)
        inproc.append(_decisions_per_s(e, 150, seed=k))
        e.close()
        par.append(_parallel_decisions_per_s(scenario, 300, seed=k))
    ratio = [p / i for p, i in zip(par, inproc, strict=True)]
    res.add(
        "parallel_2_vs_inprocess", statistics.median(ratio), "ratio", target=">= 1.5", repeats=ratio
    )
    res.add("inprocess_decisions_per_s", statistics.median(inproc), "decisions/s", repeats=inproc)
    res.add("parallel_2_decisions_per_s", statistics.median(par), "decisions/s", repeats=par)

    t1, t2 = _torchrl_parallel_decisions_per_s(scenario, 150)
    res.add("torchrl_env_decisions_per_s", t1, "decisions/s")
    res.add("torchrl_parallelenv_2_decisions_per_s", t2, "decisions/s")
    res.add("torchrl_parallelenv_2_vs_torchrl_inprocess", t2 / t1, "ratio")
    res.add("torchrl_parallelenv_2_vs_inprocess", t2 / statistics.median(inproc), "ratio")
    return res.write(runs_dir)
