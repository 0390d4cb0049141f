"""`patrol agents train|evaluate|table`: learners, one paired evaluation, the result table.

- ``train --algo dqn|ddqn|ppo|a2c``: the algorithm's YAML (agents/configs) with
  ``--set key=value`` overrides, into ``runs/agents/<scenario>/<algo>-seed<s>/``
  (resolved config, seed, versions, command, input hashes; CSV logs;
  checkpoints; ``policy.pt``); ``--resume`` continues from the last checkpoint.
- ``evaluate --policy NAME_OR_CHECKPOINT…``: heuristics and checkpoints on one
  saved set of held-out episodes (``episode_set.json``), in worker processes;
  per-episode CSV with the columns of ``experiments.patrol_runs.EPISODE_COLUMNS``.
  ``--sumo-output DIR``: each episode's SUMO FCD and tripinfo, to replay in sumo-gui.
- ``table``: mean ± 95 % CI per policy from evaluation CSVs, and the learning
  curves of training runs.
- ``sweep --algo A… --seeds N``: all of the above for a whole table, one
  ``train``/``evaluate`` subprocess per unit (``experiments.sweep``), locally
  (``--jobs``) or as Ray tasks (``--ray``); a rerun skips the finished units.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

from agents.config import CONFIG_CLASSES
from experiments.paths import resolve_scenario
from experiments.sweep import SWEEP_HEURISTICS


def register(verbs: argparse._SubParsersAction) -> None:
    t = verbs.add_parser("train", help="train DQN, Double DQN, PPO or A2C")
    t.add_argument("--algo", required=True, help=f"one of {sorted(CONFIG_CLASSES)}")
    t.add_argument("--config", default=None, help="YAML config (default: agents/configs/ALGO.yaml)")
    t.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides, e.g. optim.lr=1e-3 collector.workers=2")  # fmt: skip
    t.add_argument("--scenario", default=None, help="built scenario name or folder")
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--shifts", type=int, default=None, help="training budget in shifts")
    t.add_argument("--workers", type=int, default=None)
    t.add_argument("--runs-dir", default="runs")
    t.add_argument("--run-dir", default=None, help="default: RUNS_DIR/agents/SCENARIO/ALGO-seedS")
    t.add_argument("--build-dir", default=None)
    t.add_argument("--resume", action="store_true", help="continue from the run's last checkpoint")
    t.set_defaults(func=_train)

    e = verbs.add_parser("evaluate", help="heuristics and checkpoints on one paired episode set")
    e.add_argument("--policy", nargs="+", required=True,
                   help="heuristic names and/or checkpoints ([LABEL=]run folder or .pt)")  # fmt: skip
    e.add_argument("--scenario", default="synthetic")
    e.add_argument("--episodes", type=int, default=20, help="episodes to draw (or to use of a set)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--episode-set", default=None, help="reuse a saved episode_set.json")
    e.add_argument("--shift", default="EVENING", choices=["DAY", "EVENING", "MIDNIGHT"])
    e.add_argument("--holdout-days", type=int, default=7)
    e.add_argument("--traffic", default=None, choices=["micro", "replay", "none"],
                   help="background traffic (default: the episode set's, micro for a new set)")  # fmt: skip
    e.add_argument("--incidents-file", default=None,
                   help="held-out incidents to replay (EnvConfig.incidents_file), for a new set")  # fmt: skip
    e.add_argument("--workers", type=int, default=1)
    e.add_argument("--act", default="auto", choices=["auto", "greedy", "sample"],
                   help="trained agents: auto = greedy for DQN/DDQN, sampled (seeded by the "
                   "episode) for PPO/A2C")  # fmt: skip
    e.add_argument("--noise", type=float, default=None, metavar="FACTOR",
                   help="telemetry noise: FACTOR × every channel's default noise "
                   "(TelemetryConfig.scaled; default: as trained)")  # fmt: skip
    e.add_argument("--sumo-output", default=None, metavar="DIR",
                   help="write each episode's SUMO FCD and tripinfo (the patrol's) as "
                   "DIR/POLICY/EPISODE.fcd.xml and .tripinfo.xml, to replay it in sumo-gui; "
                   "metrics.json names them")  # fmt: skip
    e.add_argument("--runs-dir", default="runs")
    e.add_argument("--out", default=None, help="default: RUNS_DIR/agents/SCENARIO/eval")
    e.add_argument("--build-dir", default=None)
    e.set_defaults(func=_evaluate)

    r = verbs.add_parser("table", help="mean ± 95 %% CI per policy, and learning curves")
    r.add_argument("--eval", nargs="+", required=True, help="evaluation folders (episodes.csv)")
    r.add_argument("--train", nargs="*", default=[], help="training run folders (learning curves)")
    r.add_argument("--out", required=True, help="folder for table.md, table.csv, curves PNG")
    r.add_argument("--episodes", type=int, default=None, help="only the set's first N episodes")
    r.add_argument("--compare", nargs="*", default=[], metavar="A:B",
                   help="paired differences A − B (paired.md), e.g. ddqn:risk-tour ddqn:ppo")  # fmt: skip
    r.set_defaults(func=_table)

    w = verbs.add_parser("sweep", help="train every (algo, seed), evaluate them and the "
                         "heuristics on one episode set, the table; locally or on Ray")  # fmt: skip
    w.add_argument("--scenario", required=True, help="built scenario name or folder")
    w.add_argument("--algo", nargs="+", required=True, help=f"of {sorted(CONFIG_CLASSES)}")
    w.add_argument("--seeds", type=int, default=5, help="training seeds per algorithm")
    w.add_argument("--first-seed", type=int, default=0)
    w.add_argument("--shifts", type=int, default=None, help="training budget in shifts")
    w.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides for every algorithm's runs")  # fmt: skip
    w.add_argument("--heuristics", nargs="*", default=list(SWEEP_HEURISTICS))
    w.add_argument("--episode-set", default=None, help="evaluate on this saved episode_set.json")
    w.add_argument("--episodes", type=int, default=None,
                   help="episodes to draw (default 20), or to use of --episode-set (default all)")  # fmt: skip
    w.add_argument("--seed", type=int, default=0,
                   help="draws a new episode set; seeds the random heuristic")  # fmt: skip
    w.add_argument("--incidents-file", default=None, help="held-out incidents, for a new set")
    w.add_argument("--traffic", default=None, choices=["micro", "replay", "none"],
                   help="evaluation traffic (default: the set's, micro for a new set)")  # fmt: skip
    w.add_argument("--compare", nargs="*", default=None, metavar="A:B",
                   help="paired.md pairs (default: each algorithm vs the best heuristic)")  # fmt: skip
    w.add_argument("--runs-dir", default="runs")
    w.add_argument("--out", default=None,
                   help="default: RUNS_DIR/agents/SCENARIO/sweep-ALGOS-SHIFTSshifts")  # fmt: skip
    w.add_argument("--build-dir", default=None)
    w.add_argument("--jobs", type=int, default=1, help="units at a time on this machine")
    w.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the units as Ray tasks (a local instance without ADDRESS)")  # fmt: skip
    w.set_defaults(func=_sweep)


def _train(args: argparse.Namespace) -> int:
    from experiments.agent_runs import train_config, train_run

    cfg = train_config(args.algo, path=args.config, sets=args.set, seed=args.seed,
                       shifts=args.shifts, workers=args.workers)  # fmt: skip
    sdir = resolve_scenario(args.scenario or cfg.env.scenario, args.build_dir)
    run_dir = Path(
        args.run_dir or Path(args.runs_dir) / "agents" / sdir.name / f"{args.algo}-seed{cfg.seed}"
    )
    print(f"wrote {train_run(cfg, sdir, run_dir, resume=args.resume)}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from experiments.agent_runs import (
        evaluate_run,
        new_episode_set,
        noise_overrides,
        saved_episode_set,
    )

    # a terminated evaluation unwinds (and stops its worker pool) instead of orphaning it
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))

    sdir = resolve_scenario(args.scenario, args.build_dir)
    out = Path(args.out or Path(args.runs_dir) / "agents" / sdir.name / "eval")
    if args.episode_set:
        episodes = saved_episode_set(args.episode_set, sdir, args.traffic)
    else:
        episodes = new_episode_set(sdir, n=args.episodes, seed=args.seed, shift=args.shift,
                                   holdout_days=args.holdout_days, traffic=args.traffic,
                                   incidents_file=args.incidents_file)  # fmt: skip
    overrides = noise_overrides(args.noise)
    if args.sumo_output:
        overrides["sumo_output"] = str(Path(args.sumo_output).resolve())
    csv_path = evaluate_run(
        args.policy, episodes, sdir, out, n=args.episodes, workers=args.workers, seed=args.seed,
        act=args.act, env_overrides=overrides or None, on_row=_print_row,
        config={k: v for k, v in vars(args).items() if k != "func"},
    )  # fmt: skip
    print(f"wrote {csv_path}")
    return 0


def _print_row(row: dict[str, Any]) -> None:
    print(f"{row['policy']:>16} episode {row['episode']:>3}: reward {row['reward']:9.1f}  "
          f"risk {row['risk_covered']:.2f}  intercepted {row['intercepted']}", flush=True)  # fmt: skip


def _table(args: argparse.Namespace) -> int:
    from agents.results import learning_curves, paired_table, read_rows, result_table

    out = Path(args.out)
    paths = result_table([Path(d) for d in args.eval], out, episodes=args.episodes)
    if args.compare:
        rows = read_rows([Path(d) for d in args.eval])
        paths.append(paired_table(rows, _pairs(args.compare), out, episodes=args.episodes))
    if args.train:
        paths.append(learning_curves([Path(d) for d in args.train], out / "learning_curves.png",
                                     eval_dirs=[Path(d) for d in args.eval]))  # fmt: skip
    for p in paths:
        print(f"wrote {p}")
    return 0


def _pairs(items: list[str]) -> list[tuple[str, str]]:
    """``--compare A:B …`` as (A, B) pairs."""
    pairs = []
    for item in items:
        a, sep, b = item.partition(":")
        if not (sep and a and b):
            raise ValueError(f"--compare {item!r} is not A:B (e.g. ddqn:risk-tour)")
        pairs.append((a, b))
    return pairs


def _sweep(args: argparse.Namespace) -> int:
    from experiments.sweep_run import SweepSettings, run_sweep

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    if args.seeds < 1:
        raise ValueError(f"--seeds must be at least 1, not {args.seeds}")
    settings = SweepSettings(
        scenario=resolve_scenario(args.scenario, args.build_dir), algos=args.algo,
        seeds=list(range(args.first_seed, args.first_seed + args.seeds)), shifts=args.shifts,
        sets=args.set, heuristics=args.heuristics, episode_set=args.episode_set,
        episodes=args.episodes, seed=args.seed, incidents_file=args.incidents_file,
        traffic=args.traffic, compare=None if args.compare is None else _pairs(args.compare),
        out=Path(args.out) if args.out else None, runs_dir=Path(args.runs_dir), jobs=args.jobs,
        ray=args.ray,
    )  # fmt: skip
    lines, paths = run_sweep(settings, _say)
    for line in lines:
        print(line, flush=True)
    for p in paths:
        print(f"wrote {p}")
    return 0 if paths else 1


def _say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)
