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
import dataclasses
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from agents.config import CONFIG_CLASSES, TrainConfig, config_from_dict, load_config
from experiments.paths import resolve_scenario
from experiments.runinfo import write_run_info

if TYPE_CHECKING:  # the verbs import what they run: `patrol agents --help` loads no torch
    from agents.episodes import EpisodeSet

SWEEP_HEURISTICS = ("risk-tour", "idleness", "greedy", "fixed-loop", "random")
# what a sweep's output depends on: a rerun with other values would mix two studies
SWEEP_FIXED = ("scenario", "set", "shifts", "episodes", "seed", "traffic", "incidents_file")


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


def train_config(
    algo: str,
    *,
    path: str | None = None,
    sets: Sequence[str] = (),
    seed: int | None = None,
    shifts: int | None = None,
    workers: int | None = None,
) -> TrainConfig:
    """The config `train` runs with: the YAML, ``--set`` overrides, then the flags (the sweep
    reads it too, for its Ray CPUs and its run.json)."""
    overrides = list(sets)
    for key, value in (("seed", seed), ("collector.total_shifts", shifts),
                       ("collector.workers", workers)):  # fmt: skip
        if value is not None:
            overrides.append(f"{key}={value}")
    return load_config(algo, path=path, overrides=overrides)


def _train(args: argparse.Namespace) -> int:
    from agents.train import check_training_env, train

    cfg = train_config(args.algo, path=args.config, sets=args.set, seed=args.seed,
                       shifts=args.shifts, workers=args.workers)  # fmt: skip
    scenario = args.scenario or cfg.env.scenario
    sdir = resolve_scenario(scenario, args.build_dir)
    run_dir = Path(
        args.run_dir or Path(args.runs_dir) / "agents" / sdir.name / f"{args.algo}-seed{cfg.seed}"
    )
    if args.resume:
        from agents.training import resume_state  # torch: only when a run is resumed

        state, _ = resume_state(run_dir, args.algo)
        saved = config_from_dict(state["config"])
        # the budget may be extended on resume; anything else must be the run's own
        saved.collector = dataclasses.replace(
            saved.collector,
            total_shifts=cfg.collector.total_shifts,
            total_frames=cfg.collector.total_frames,
        )
        cfg = saved
    else:
        cfg.env.scenario = str(sdir.resolve())
        if (run_dir / "checkpoints").exists():
            msg = (
                f"{run_dir} already holds a run: pass --resume to continue it or another --run-dir"
            )
            raise ValueError(msg)
    check_training_env(cfg)  # a refused training leaves no run folder behind
    write_run_info(
        run_dir / "resumed" if args.resume else run_dir, config=dataclasses.asdict(cfg), seed=cfg.seed,
        inputs=_scenario_inputs(sdir),
    )  # fmt: skip
    policy = train(cfg, run_dir, resume=args.resume)
    print(f"wrote {policy}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from agents.evaluate import evaluate
    from experiments.patrol_runs import write_rows

    # a terminated evaluation unwinds (and stops its worker pool) instead of orphaning it
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))

    sdir = resolve_scenario(args.scenario, args.build_dir)
    out = Path(args.out or Path(args.runs_dir) / "agents" / sdir.name / "eval")
    if args.episode_set:
        episodes = _saved_episode_set(args.episode_set, sdir, args.traffic)
    else:
        episodes = new_episode_set(sdir, n=args.episodes, seed=args.seed, shift=args.shift,
                                   holdout_days=args.holdout_days, traffic=args.traffic,
                                   incidents_file=args.incidents_file)  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    episodes.save(out / "episode_set.json")
    overrides = {"sumo_output": str(Path(args.sumo_output).resolve())} if args.sumo_output else None
    rows = []
    for row in evaluate(args.policy, episodes, sdir, n=args.episodes, workers=args.workers,
                        seed=args.seed, act=args.act, env_overrides=overrides):  # fmt: skip
        rows.append(row)
        write_rows(rows, out)  # after every episode: a stopped evaluation keeps what it did
        print(f"{row['policy']:>16} episode {row['episode']:>3}: reward {row['reward']:9.1f}  "
              f"risk {row['risk_covered']:.2f}  intercepted {row['intercepted']}", flush=True)  # fmt: skip
    write_run_info(
        out, config={k: v for k, v in vars(args).items() if k != "func"}, seed=args.seed,
        inputs=[*_scenario_inputs(sdir), out / "episode_set.json", *_checkpoint_files(args.policy)],
    )  # fmt: skip
    print(f"wrote {out / 'episodes.csv'}")
    return 0


def _checkpoint_files(policies: list[str]) -> list[Path]:
    """The checkpoint file each ``[LABEL=]PATH`` policy evaluates (heuristic names have none)."""
    from agents.checkpoint import resolve

    paths = [Path(p.partition("=")[2] or p) for p in policies]
    return [resolve(p) for p in paths if p.exists()]


def _saved_episode_set(path: str, sdir: Path, traffic: str | None) -> EpisodeSet:
    """A saved episode set of this scenario, its traffic mode overridden when asked."""
    from agents.episodes import EpisodeSet

    episodes = EpisodeSet.load(path)
    if episodes.scenario != sdir.name:
        raise ValueError(f"{path} is an episode set of {episodes.scenario!r}, not {sdir.name!r}")
    if traffic:
        episodes.env["traffic"] = traffic
    return episodes


def new_episode_set(
    sdir: Path,
    *,
    n: int,
    seed: int,
    shift: str,
    holdout_days: int,
    traffic: str | None = None,
    incidents_file: str | None = None,
) -> EpisodeSet:
    """A new set of held-out episodes, in full traffic unless told (`evaluate` and the sweep)."""
    from agents.episodes import EpisodeSet

    env: dict[str, Any] = {"traffic": traffic or "micro"}
    if incidents_file:
        env |= {"incidents": "replay", "incidents_file": str(Path(incidents_file))}
    return EpisodeSet.draw(sdir, n=n, seed=seed, shift=shift, holdout_days=holdout_days, env=env)


def _scenario_inputs(sdir: Path) -> list[Path]:
    """What a run reads of the scenario: its scenario.yaml and risk tables (hashed)."""
    from patrol_io.scenario_file import risk_table_paths, scenario_file

    return [scenario_file(sdir), *risk_table_paths(sdir).values()]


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
    from agents.baselines import POLICIES
    from agents.results import learning_curves, paired_table, read_rows, result_table, summarise
    from experiments import sweep

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    if args.seeds < 1 or args.jobs < 1:
        raise ValueError(f"--seeds and --jobs must be at least 1, not {args.seeds}, {args.jobs}")
    sdir = resolve_scenario(args.scenario, args.build_dir).resolve()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    # every config is built here, so a bad --set fails before any unit starts
    cfgs = {a: train_config(a, sets=args.set, seed=seeds[0], shifts=args.shifts) for a in args.algo}
    unknown = sorted(set(args.heuristics) - set(POLICIES))
    if unknown:
        raise ValueError(f"unknown heuristics {unknown}; choose from {sorted(POLICIES)}")
    if args.episode_set and args.incidents_file:
        raise ValueError("--incidents-file is for a new episode set, not with --episode-set")
    first = next(iter(cfgs.values()))
    if len({(c.env.shift, c.env.holdout_days) for c in cfgs.values()}) > 1:
        raise ValueError("the algorithms' configs train on different shifts or held-out days")
    shifts = first.collector.total_shifts
    out = Path(args.out or Path(args.runs_dir) / "agents" / sdir.name
               / f"sweep-{'-'.join(args.algo)}-{shifts}shifts").resolve()  # fmt: skip
    config = {
        "scenario": str(sdir), "algos": args.algo, "seeds": seeds, "shifts": args.shifts,
        "set": list(args.set), "heuristics": args.heuristics, "episodes": args.episodes,
        "seed": args.seed, "episode_set": args.episode_set, "traffic": args.traffic,
        "incidents_file": args.incidents_file, "jobs": args.jobs, "ray": args.ray,
        "train": {a: dataclasses.asdict(c) for a, c in cfgs.items()},
    }  # fmt: skip
    _same_sweep(out, config)
    episodes = _sweep_episode_set(args, sdir, out, first)
    n = (
        len(episodes.episodes)
        if args.episodes is None
        else min(args.episodes, len(episodes.episodes))
    )
    write_run_info(out, config=config, seed=args.first_seed,
                   inputs=[*_scenario_inputs(sdir), out / "episode_set.json"])  # fmt: skip

    units = sweep.units(
        out, scenario=sdir, cpus={a: c.collector.workers for a, c in cfgs.items()}, seeds=seeds,
        sets=args.set, shifts=args.shifts, heuristics=args.heuristics, episodes=n, seed=args.seed,
    )  # fmt: skip
    todo, skipped = sweep.plan(units, _say)
    if args.ray is not None:
        outcomes = sweep.run_ray(todo, address=args.ray, say=_say) if todo else []
    else:
        outcomes = sweep.run_local(todo, jobs=args.jobs, say=_say)
    outcomes = sorted([*skipped, *outcomes], key=lambda o: units.index(o.unit))
    for line in sweep.summary(outcomes):
        print(line, flush=True)
    if any(o.status in ("failed", "blocked") for o in outcomes):
        print(f"table not written: rerun the same command to finish the sweep ({out})")
        return 1

    eval_dirs = [u.folder for u in units if not u.is_train]
    table = out / "table"
    paths = result_table(eval_dirs, table)
    rows = read_rows(eval_dirs)
    if args.compare is not None:
        pairs = _pairs(args.compare)
    elif args.heuristics:
        best = summarise(read_rows([out / "eval" / "heuristics"]))[0].policy
        pairs = [(a, best) for a in args.algo]
    else:
        pairs = []
    if pairs and n >= 2:
        paths.append(paired_table(rows, pairs, table))
    paths.append(learning_curves([u.folder for u in units if u.is_train],
                                 table / "learning_curves.png", eval_dirs=eval_dirs))  # fmt: skip
    for p in paths:
        print(f"wrote {p}")
    return 0


def _say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)


def _same_sweep(out: Path, config: dict[str, Any]) -> None:
    """Refuse to finish a sweep in ``out`` with settings its finished units did not use."""
    saved_path = out / "config.yaml"
    if not saved_path.is_file():
        return
    saved = yaml.safe_load(saved_path.read_text()) or {}
    diffs = [f"{k}: {saved.get(k)!r} there, {config[k]!r} now" for k in SWEEP_FIXED
             if saved.get(k) != config[k]]  # fmt: skip
    if diffs:
        msg = f"{out} holds a sweep with other settings ({'; '.join(diffs)}): use another --out"
        raise ValueError(msg)


def _sweep_episode_set(
    args: argparse.Namespace, sdir: Path, out: Path, cfg: TrainConfig
) -> EpisodeSet:
    """The sweep's one episode set: kept from an earlier run, copied from --episode-set, or drawn."""
    from agents.episodes import EpisodeSet

    path = out / "episode_set.json"
    if args.episode_set:
        episodes = _saved_episode_set(args.episode_set, sdir, args.traffic)
    elif path.is_file():
        return EpisodeSet.load(path)
    else:
        episodes = new_episode_set(sdir, n=args.episodes or 20, seed=args.seed,
                                   shift=cfg.env.shift, holdout_days=cfg.env.holdout_days,
                                   traffic=args.traffic, incidents_file=args.incidents_file)  # fmt: skip
    if path.is_file() and EpisodeSet.load(path) != episodes:
        raise ValueError(
            f"{path} is another episode set than {args.episode_set}: use another --out"
        )
    episodes.save(path)
    return episodes
