"""Profile a short DDQN training run: the learner's process and its worker's, in CPU time.

    python tools/profile_training.py --frames 3000 --obs-mode reach --out /tmp/prof

writes ``main.prof`` (the learner: acting, transitions, buffer, updates) and
``worker0.prof`` (the env: SUMO stepping, observations, the pipe) and prints the
run's ``summary.json``. CPU time (``time.process_time``), not wall time, so that a
loaded machine does not hide where the work is; read the files with ``pstats``.
docs/benchmarks.md ("Where a training decision's time goes") has the breakdown.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import agents.collect
from agents.config import load_config
from agents.episodes import TrainingEnvFactory
from agents.train import train

OUT_VAR = "PATROL_PROFILE_OUT"


class ProfiledEnvFactory(TrainingEnvFactory):
    """A training worker's env whose process runs under cProfile until the env closes."""

    def __call__(self) -> Any:
        env = super().__call__()
        prof = cProfile.Profile(time.process_time)
        prof.enable()
        close = env.close
        path = Path(os.environ[OUT_VAR]) / f"worker{self.worker}.prof"

        def close_and_dump() -> None:
            prof.disable()
            prof.dump_stats(path)
            close()

        env.close = close_and_dump  # type: ignore[method-assign]
        return env


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=3000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--obs-mode", default="reach")
    p.add_argument("--traffic", default="replay")
    p.add_argument("--scenario", default="build/scenarios/synthetic")
    p.add_argument("--out", default=".")
    p.add_argument("--set", nargs="*", default=[], help="more config overrides")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    os.environ[OUT_VAR] = str(out.resolve())  # the spawned workers inherit it
    agents.collect.TrainingEnvFactory = ProfiledEnvFactory  # type: ignore[misc]
    sets = [f"collector.total_frames={args.frames}", f"collector.workers={args.workers}",
            f"env.obs_mode={args.obs_mode}", f"env.traffic={args.traffic}",
            "logger.progress=false", "logger.tensorboard=false", *args.set]  # fmt: skip
    cfg = load_config("ddqn", overrides=sets)
    cfg.env.scenario = args.scenario
    with tempfile.TemporaryDirectory() as tmp:
        prof = cProfile.Profile(time.process_time)
        prof.enable()
        train(cfg, tmp)
        prof.disable()
        prof.dump_stats(out / "main.prof")
        print(json.dumps(json.loads((Path(tmp) / "summary.json").read_text()), indent=1))


if __name__ == "__main__":
    main()
