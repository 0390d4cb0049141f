"""The units of a sweep (train and evaluate runs) and the two ways of running them.

`patrol agents sweep` is the study's whole result table in one command: one
training run per (algorithm, seed), one evaluation per run and one of the
heuristics, all on one episode set, then the table. Each unit is its own
``patrol agents …`` subprocess (libsumo allows one simulation per process), so a
unit runs the very code a researcher would type, and any machine with the
project installed can run it:

- locally, ``jobs`` at a time (:func:`run_local`; threads that wait on
  subprocesses, so the pool's workers are those subprocesses), or
- as Ray tasks (:func:`run_ray`), each asking for the CPUs its training run's
  ``collector.workers`` uses; an evaluation task takes its training task's
  result as an argument, so Ray starts it only after that run has finished.
  On a cluster every node needs the project installed and the sweep's folder
  on a file system they share.

A unit is finished when its output is (``policy.pt``; an evaluation's
``metrics.json`` with every expected row, written after its policy), and is
then skipped: rerunning a killed sweep finishes it. What a unit runs is
decided when it starts, where it runs: a training run with a complete
checkpoint resumes (``train --resume``), so a retried Ray task resumes too.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.patrol_runs import EDGE_TIME_FILE

PATROL = ["-m", "experiments.cli"]  # after the interpreter that runs the unit


# the heuristics a sweep evaluates beside its learners (here, light: the CLI's help reads it)
SWEEP_HEURISTICS = ("risk-tour", "idleness", "greedy", "fixed-loop", "random")


class RayNotInstalledError(ValueError):
    """``--ray`` without the ray package."""


@dataclass(frozen=True)
class Unit:
    """One ``patrol agents train|evaluate`` run of the sweep, and how to tell it is done."""

    name: str
    """train/<algo>-seed<k>, eval/<algo>-seed<k> or eval/heuristics"""
    folder: Path
    argv: tuple[str, ...]
    """``patrol`` arguments (``--resume`` is added when the run has a checkpoint)"""
    log: Path
    cpus: int = 1
    needs: str | None = None
    """the training unit an evaluation evaluates"""
    rows: frozenset[tuple[str, int]] = frozenset()
    """an evaluation's expected (policy, episode) rows"""
    policy: Path | None = None
    """an evaluation's checkpoint: a newer one (retrained) makes the evaluation stale"""

    @property
    def is_train(self) -> bool:
        return self.name.split("/")[-2] == "train"  # [PREFIX/]train/<run>

    def finished(self) -> str | None:
        """Why the unit needs no run (its output is complete), or None."""
        if self.is_train:
            return "policy.pt" if (self.folder / "policy.pt").is_file() else None
        metrics = self.folder / "metrics.json"
        try:
            got = {(r["policy"], int(r["episode"])) for r in json.loads(metrics.read_text())}
        except (OSError, ValueError, KeyError, TypeError):
            return None  # missing, or cut by a kill while being written
        if got != self.rows:
            return None  # a stopped evaluation writes its rows as it goes
        if not (self.folder / EDGE_TIME_FILE).is_file():
            return None  # evaluated before the patrol's time per edge was recorded
        if self.policy and not (
            self.policy.is_file() and self.policy.stat().st_mtime_ns <= metrics.stat().st_mtime_ns
        ):
            return None  # retrained since
        return "metrics.json complete"

    def command(self) -> list[str]:
        """The arguments to run now: a training run with a checkpoint resumes from it."""
        if not self.is_train:
            return list(self.argv)
        from agents.checkpoint import latest_checkpoint

        if latest_checkpoint(self.folder) is not None:
            return [*self.argv, "--resume"]
        # killed while writing its first checkpoint: nothing to resume, and `train` refuses
        # a folder with checkpoints/, so it starts over
        shutil.rmtree(self.folder / "checkpoints", ignore_errors=True)
        return list(self.argv)


def units(
    out: Path,
    *,
    scenario: Path,
    cpus: dict[str, int],
    seeds: list[int],
    sets: list[str],
    shifts: int | None,
    heuristics: list[str],
    episodes: int,
    seed: int,
    prefix: str = "",
) -> list[Unit]:
    """Train and evaluate units of every (algorithm, seed) of ``cpus``, then the heuristics'.

    ``prefix`` (``"<scenario>/"``) keeps unit names apart when one run holds several sweeps.
    """
    on_set = ["--scenario", str(scenario), "--episode-set", str(out / "episode_set.json"),
              "--episodes", str(episodes), "--seed", str(seed)]  # fmt: skip
    budget = ["--shifts", str(shifts)] if shifts is not None else []
    found = []
    for algo, n_cpus in cpus.items():
        for k in seeds:
            run = f"{algo}-seed{k}"
            train, ev = out / "train" / run, out / "eval" / run
            found.append(Unit(
                f"{prefix}train/{run}", train, ("agents", "train", "--algo", algo, "--scenario",
                str(scenario), "--seed", str(k), *budget, "--run-dir", str(train), "--set", *sets),
                out / "logs" / f"train-{run}.log", cpus=n_cpus,
            ))  # fmt: skip
            found.append(Unit(
                f"{prefix}eval/{run}", ev, ("agents", "evaluate", "--policy", f"{run}={train}",
                *on_set, "--out", str(ev)), out / "logs" / f"eval-{run}.log",
                needs=f"{prefix}train/{run}",
                rows=frozenset((run, e) for e in range(episodes)), policy=train / "policy.pt",
            ))  # fmt: skip
    for name, group in heuristic_units(heuristics):
        ev = out / "eval" / name
        found.append(Unit(
            f"{prefix}eval/{name}", ev, ("agents", "evaluate", "--policy", *group, *on_set,
            "--out", str(ev)), out / "logs" / f"eval-{name}.log",
            rows=frozenset((h, e) for h in group for e in range(episodes)),
        ))  # fmt: skip
    return found


def heuristic_units(heuristics: list[str]) -> list[tuple[str, list[str]]]:
    """(unit name, its heuristics): the five of :data:`SWEEP_HEURISTICS` named share one unit,
    ``heuristics``, and any other (``oracle-plan``, minutes a shift) has its own, so that
    adding it to a sweep never evaluates the five again (nor drops its rows from their unit)."""
    light = [h for h in heuristics if h in SWEEP_HEURISTICS]
    return ([("heuristics", light)] if light else []) + [
        (h, [h]) for h in heuristics if h not in SWEEP_HEURISTICS
    ]


@dataclass
class Outcome:
    unit: Unit
    status: str
    """ran, skipped, failed or blocked (what it needs failed)"""
    detail: str = ""
    wall_s: float = 0.0
    rc: int | None = None


def run_unit(unit: Unit, needed: Outcome | None = None) -> Outcome:
    """Run one unit in a subprocess of this interpreter, output into its log (a Ray task too)."""
    if needed is not None and needed.status in ("failed", "blocked"):
        return Outcome(unit, "blocked", f"{needed.unit.name} failed")
    if (why := unit.finished()) is not None:  # a retried task whose first try had finished
        return Outcome(unit, "skipped", why)
    argv = unit.command()
    unit.log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with unit.log.open("w") as log:
        log.write("$ patrol " + " ".join(argv) + "\n")
        log.flush()
        rc = _call([sys.executable, *PATROL, *argv], log)
    wall = time.perf_counter() - t0
    if rc != 0:
        return Outcome(unit, "failed", f"exit {rc}; log {unit.log}", wall, rc)
    return Outcome(unit, "ran", "resumed" if "--resume" in argv else "", wall, rc)


_LIVE: set[subprocess.Popen] = set()
_LIVE_LOCK = threading.Lock()


def _call(cmd: list[str], log: Any) -> int:
    # its own process group, so that stopping it stops the env workers it spawned too
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    with _LIVE_LOCK:
        _LIVE.add(proc)
    try:
        return proc.wait()
    finally:
        with _LIVE_LOCK:
            _LIVE.discard(proc)


def _stop_live() -> None:
    """A stopped sweep stops its units (a killed one resumes them on the next run)."""
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for p in procs:
        _signal_group(p, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            _signal_group(p, signal.SIGKILL)


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):  # ended meanwhile
        os.killpg(proc.pid, sig)


Report = Callable[[str], None]


def _started(unit: Unit, say: Report) -> None:
    say(f"started  {unit.name}")


def _ended(o: Outcome, say: Report) -> None:
    if o.status == "ran":
        say(f"finished {o.unit.name} in {o.wall_s:.1f} s" + (f" ({o.detail})" if o.detail else ""))
    elif o.status == "failed":
        say(f"FAILED   {o.unit.name} after {o.wall_s:.1f} s ({o.detail})")
    else:
        say(f"{o.status:<8} {o.unit.name} ({o.detail})")


def plan(units: Iterable[Unit], say: Report) -> tuple[list[Unit], list[Outcome]]:
    """(units to run, finished ones skipped); a retrained run's evaluation is run again."""
    todo, skipped = [], []
    units = list(units)
    rerun = {u.name for u in units if u.finished() is None}
    for u in units:
        why = u.finished()
        if why is not None and u.needs not in rerun:
            skipped.append(Outcome(u, "skipped", why))
            _ended(skipped[-1], say)
        else:
            todo.append(u)
    return todo, skipped


def run_local(units: list[Unit], *, jobs: int, say: Report) -> list[Outcome]:
    """Run the units ``jobs`` at a time, each evaluation after its training run."""
    outcomes: dict[str, Outcome] = {}
    pending = list(units)
    names = {u.name for u in units}
    running: dict[Future[Outcome], Unit] = {}
    with ThreadPoolExecutor(max(1, jobs)) as pool:
        try:
            while pending or running:
                for u in list(pending):
                    if len(running) >= max(1, jobs):
                        break
                    if u.needs in names and u.needs not in outcomes:
                        continue  # its training run has not ended yet
                    pending.remove(u)
                    needed = outcomes.get(u.needs) if u.needs else None
                    if needed is None or needed.status in ("ran", "skipped"):
                        _started(u, say)
                    running[pool.submit(run_unit, u, needed)] = u
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    o = f.result()
                    outcomes[running.pop(f).name] = o
                    _ended(o, say)
        except BaseException:
            pending.clear()
            _stop_live()
            raise
    return [outcomes[u.name] for u in units]


def run_ray(units: list[Unit], *, address: str | None, say: Report) -> list[Outcome]:
    """Each unit a Ray task (CPUs: the run's workers); an evaluation waits on its training task."""
    try:
        import ray
    except ImportError:
        msg = "--ray needs the ray package: pip install 'patrol-testbed[ray]' (or drop --ray)"
        raise RayNotInstalledError(msg) from None
    if not ray.is_initialized():
        ray.init(address=address or None, log_to_driver=False)
    task: Any = ray.remote(run_unit)  # typed by arity, which the default argument confuses
    refs: dict[str, Any] = {}
    for u in sorted(units, key=lambda u: not u.is_train):  # training tasks first
        needed = refs.get(u.needs) if u.needs else None
        refs[u.name] = task.options(num_cpus=u.cpus, name=u.name).remote(u, needed)
        say(f"queued   {u.name} ({u.cpus} CPU)")
    by_ref = {ref: name for name, ref in refs.items()}
    outcomes: dict[str, Outcome] = {}
    left = list(by_ref)
    try:
        while left:
            done, left = ray.wait(left, num_returns=1)
            for ref in done:
                o = ray.get(ref)
                outcomes[by_ref[ref]] = o
                _ended(o, say)
    except BaseException:
        for ref in left:
            ray.cancel(ref, force=True)
        raise
    return [outcomes[u.name] for u in units]


def summary(outcomes: list[Outcome]) -> list[str]:
    """What ran, what was skipped, what failed (with its log) and what it kept from running."""
    by: dict[str, list[Outcome]] = {}
    for o in outcomes:
        by.setdefault(o.status, []).append(o)
    counts = ", ".join(f"{len(by.get(s, []))} {s}" for s in ("ran", "skipped", "failed", "blocked"))
    lines = [f"sweep: {len(outcomes)} units: {counts}"]
    for status in ("ran", "skipped", "failed", "blocked"):
        for o in by.get(status, []):
            lines.append(f"  {status:<8} {o.unit.name}" + (f": {o.detail}" if o.detail else ""))
    return lines
