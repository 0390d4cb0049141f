"""`runs/bench/train.json`: what learning costs on top of driving the env.

On the synthetic city with background traffic, for DDQN and PPO with 1 and 2
free-running workers (``agents.collect``), a short training run (ε from 1.0,
DDQN updates from the 30th decision on, PPO every 64) gives:

- ``<algo>_w<n>_frames_per_s``: decisions per wall second;
- ``<algo>_w<n>_sim_h_per_wall_h``: simulated patrol hours per wall hour;
- ``<algo>_w<n>_train_vs_env``: that ÷ the same workers' simulated hours per wall
  hour under a random policy with no learning (simulated time, not decisions: a
  dwell is one decision of 300 s) — target ≥ 0.8. Each training repeat is divided
  by the random repeat of its seed: the same dates, so the same background traffic
  (a Saturday's evening and a Tuesday's differ by more than learning costs);
- ``<algo>_workers_2_vs_1``: simulated hours per wall hour, 2 workers ÷ 1 —
  target ≥ 1.5;
- ``<algo>_w<n>_learner_share``: the learner's share of the wall time;
- ``train_vs_env_replay``: the same ratio for DDQN with 1 worker in ``replay``
  (recorded traffic: the env is ~20× faster than in micro, so what the learner
  costs per decision shows) — target ≥ 0.5; its parts are
  ``random_w1_replay_sim_h_per_wall_h`` and ``ddqn_w1_replay_sim_h_per_wall_h``, and
  ``ppo_w1_train_vs_env_replay`` is PPO's;
- ``free_running_vs_lockstep_w2``: random-policy simulated hours per wall hour of 2
  free-running workers ÷ the same 2 stepped in lockstep (each step waits for the
  slower worker, as TorchRL's synchronous collectors do) — why training uses the
  free-running workers.

Wall time counts from the first decision (worker start-up excluded); each
figure is the median of the repeats within this run (their spread beside it);
``load_1min`` says how busy the machine was.
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from agents.collect import Workers
from agents.config import load_config
from agents.train import check_training_env, train
from experiments.bench._common import BenchResult
from patrol_sim.default_scenario import default_scenario
from patrol_sim.traffic import TrafficRecordingError, record_traffic

REPEATS = 5
FRAMES = {"micro": 300, "replay": 1500}
"""decisions per measurement (a random shift has ~250: dwells are 300 s each); replay
decides ~20× faster, so it gets more for a wall time long enough to measure"""


def _config(algo: str, scenario: str, workers: int, seed: int, traffic: str = "micro") -> object:
    sets = [f"collector.total_frames={FRAMES[traffic]}", f"collector.workers={workers}",
            f"seed={seed}", f"env.traffic={traffic}", "logger.progress=false",
            "logger.tensorboard=false"]  # fmt: skip
    sets += ["buffer.learning_starts=30"] if algo == "ddqn" else ["optim.frames_per_batch=64"]
    cfg = load_config(algo, overrides=sets)
    cfg.env.scenario = scenario
    return cfg


def _train_once(
    algo: str, scenario: str, workers: int, seed: int, traffic: str = "micro"
) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        train(_config(algo, scenario, workers, seed, traffic), tmp)  # type: ignore[arg-type]
        return json.loads((Path(tmp) / "summary.json").read_text())


def _random_once(scenario: str, workers: int, seed: int, traffic: str = "micro") -> float:
    """Simulated hours per wall hour of the same workers under a random policy."""
    rng = np.random.default_rng(seed)
    with Workers(_config("ddqn", scenario, workers, seed, traffic)) as w:  # type: ignore[arg-type]
        for i, obs in enumerate(w.reset()):
            w.send(i, _random_action(obs, rng))
        t0, frames, sim = time.perf_counter(), 0, 0.0
        while frames < FRAMES[traffic]:
            for i, tr, _ in w.poll():
                frames += 1
                sim += float(tr["next", "elapsed_s"])
                w.send(i, _random_action(w.obs[i], rng))
        wall = time.perf_counter() - t0
        w.poll()  # the last actions in flight
    return sim / wall


def _random_lockstep(scenario: str, workers: int, seed: int) -> float:
    """The same, stepping all workers together (a lockstep collector's model of waiting)."""
    rng = np.random.default_rng(seed)
    with Workers(_config("ddqn", scenario, workers, seed)) as w:  # type: ignore[arg-type]
        obs = [o for o, _ in w.venv.reset()]
        t0, frames, sim = time.perf_counter(), 0, 0.0
        while frames < FRAMES["micro"]:
            actions = [int(rng.choice(np.flatnonzero(o["action_mask"]))) for o in obs]
            results = w.venv.step(actions)
            obs = [r[0] for r in results]
            for _, _, term, trunc, info in results:
                final = info.get("final_info", info) if term or trunc else info
                sim += float(final["elapsed_s"])
            frames += workers
        return sim / (time.perf_counter() - t0)


def _random_action(obs: object, rng: np.random.Generator) -> object:
    td = obs.clone()  # type: ignore[attr-defined]
    td["action"] = torch.tensor(int(rng.choice(np.flatnonzero(td["action_mask"].numpy()))))
    return td


def add_train_vs_env(
    res: BenchResult,
    key: str,
    train_sim_h: list[float],
    random_sim_h: list[float],
    *,
    target: str | None = None,
) -> list[float]:
    """Training's simulated hours per wall hour ÷ the random policy's, seed by seed (the
    same dates, so the same traffic), into ``key``: the median of the per-seed ratios,
    the ratios as its repeats. Returns the ratios."""
    if len(train_sim_h) != len(random_sim_h) or not train_sim_h:
        msg = f"{key}: {len(train_sim_h)} training repeats against {len(random_sim_h)} random"
        raise ValueError(msg)
    ratios = [t / r for t, r in zip(train_sim_h, random_sim_h, strict=True)]
    res.add(key, statistics.median(ratios), "ratio", target=target, repeats=ratios)
    return ratios


def _replay(res: BenchResult, scenario: str) -> None:
    """``train_vs_env_replay``: 1 worker in replay, DDQN (the target) and PPO, by seed."""
    try:
        check_training_env(_config("ddqn", scenario, 1, 0, "replay"))  # type: ignore[arg-type]
    except TrafficRecordingError:  # none yet, or stale, or without the training shift
        record_traffic(scenario, shifts=["EVENING"])
    seeds = range(REPEATS)
    env = [_random_once(scenario, 1, seed, "replay") for seed in seeds]
    res.add("random_w1_replay_sim_h_per_wall_h", statistics.median(env), "h/h", repeats=env)
    for algo, key, target in (("ddqn", "train_vs_env_replay", ">= 0.5"),
                              ("ppo", "ppo_w1_train_vs_env_replay", None)):  # fmt: skip
        runs = [_train_once(algo, scenario, 1, seed, "replay") for seed in seeds]
        sim = [r["sim_hours_per_wall_hour"] for r in runs]
        share = [r["learner_share"] for r in runs]
        res.add(f"{algo}_w1_replay_sim_h_per_wall_h", statistics.median(sim), "h/h", repeats=sim)
        res.add(f"{algo}_w1_replay_learner_share", statistics.median(share), "share",
                repeats=share)  # fmt: skip
        add_train_vs_env(res, key, sim, env, target=target)


def run(
    *, runs_dir: str | Path, data_dir: str | Path | None = None, build: str | Path = "build"
) -> Path:
    res = BenchResult("train")
    scenario = str(default_scenario(build))
    res.add("load_1min_start", os.getloadavg()[0], "load average")
    env_rates = {}
    for workers in (1, 2):
        env_rates[workers] = [_random_once(scenario, workers, seed) for seed in range(REPEATS)]
        res.add(f"random_w{workers}_sim_h_per_wall_h", statistics.median(env_rates[workers]),
                "h/h", repeats=env_rates[workers])  # fmt: skip
    lock = [_random_lockstep(scenario, 2, seed) for seed in range(REPEATS)]
    res.add("random_w2_lockstep_sim_h_per_wall_h", statistics.median(lock), "h/h", repeats=lock)
    free = [f / s for f, s in zip(env_rates[2], lock, strict=True)]
    res.add("free_running_vs_lockstep_w2", statistics.median(free), "ratio", repeats=free)
    for algo in ("ddqn", "ppo"):
        rate = {}
        for workers in (1, 2):
            runs = [_train_once(algo, scenario, workers, seed) for seed in range(REPEATS)]
            key = f"{algo}_w{workers}"
            fps = [r["frames_per_s"] for r in runs]
            sim = [r["sim_hours_per_wall_hour"] for r in runs]
            share = [r["learner_share"] for r in runs]
            rate[workers] = statistics.median(sim)
            res.add(f"{key}_frames_per_s", statistics.median(fps), "decisions/s", repeats=fps)
            res.add(f"{key}_sim_h_per_wall_h", rate[workers], "h/h", repeats=sim)
            add_train_vs_env(res, f"{key}_train_vs_env", sim, env_rates[workers],
                             target=">= 0.8")  # fmt: skip
            res.add(f"{key}_learner_share", statistics.median(share), "share", repeats=share)
        res.add(f"{algo}_workers_2_vs_1", rate[2] / rate[1], "ratio", target=">= 1.5")
    _replay(res, scenario)
    res.add("load_1min_end", os.getloadavg()[0], "load average")
    return res.write(runs_dir)
