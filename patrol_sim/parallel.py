"""N patrol environments in N processes (libsumo is one simulation per process).

A lean transport: one ``multiprocessing`` pipe per worker carrying small
numpy arrays, workers spawned (not forked: libsumo and torch dislike fork),
each pinned to one BLAS/OpenMP thread so two workers on two cores don't fight.
Workers step independently: ``send``/``poll`` let a caller keep every worker
busy (no lockstep wait for the slowest decision), and ``step`` gives the
synchronous batch API.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np


def _worker(conn: Connection, factory: Callable[[], Any], index: int) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    env = factory()
    try:
        while True:
            cmd, arg = conn.recv()
            if cmd == "step":
                obs, r, term, trunc, info = env.step(arg)
                if term or trunc:
                    final = info
                    obs, info = env.reset()
                    info = {"final_info": final, **info}
                conn.send((obs, r, term, trunc, _lite(info)))
            elif cmd == "reset":
                seed, options = arg
                obs, info = env.reset(seed=seed, options=options)
                conn.send((obs, _lite(info)))
            elif cmd == "call":
                name, args = arg
                conn.send(getattr(env, name)(*args))
            elif cmd == "close":
                break
    finally:
        env.close()
        conn.close()


class WorkerError(RuntimeError):
    """A worker process died (its env crashed, or it was killed)."""


def _lite(info: dict[str, Any]) -> dict[str, Any]:
    """Only what crosses the pipe cheaply (the mask is already in the observation)."""
    return {k: v for k, v in info.items() if k != "action_mask"}


class ProcessVectorEnv:
    """``n`` copies of an env made by ``factory`` (picklable), each in its own process.

    ``factory`` may also be a sequence of ``n`` factories, one per worker (e.g.
    each with its own seed schedule).
    """

    def __init__(self, factory: Callable[[], Any] | Sequence[Callable[[], Any]], n: int) -> None:
        ctx = mp.get_context("spawn")
        factories = list(factory) if isinstance(factory, Sequence) else [factory] * n
        if len(factories) != n:
            raise ValueError(f"{len(factories)} env factories for {n} workers")
        self.n = n
        self.conns: list[Connection] = []
        self.procs = []
        for i in range(n):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, factories[i], i), daemon=True)
            p.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(p)
        self._busy = [False] * n

    def reset(
        self, seeds: list[int | None] | None = None, options: dict | None = None
    ) -> list[Any]:
        seeds = seeds or [None] * self.n
        for i, s in enumerate(seeds):
            self._send(i, ("reset", (s, options)))
        return [self._recv(i) for i in range(self.n)]

    def send(self, i: int, action: int) -> None:
        self._send(i, ("step", int(action)))
        self._busy[i] = True

    def _send(self, i: int, msg: tuple[str, Any]) -> None:
        try:
            self.conns[i].send(msg)
        except (BrokenPipeError, ConnectionResetError, EOFError) as exc:
            raise self._died(i) from exc

    def _recv(self, i: int) -> Any:
        try:
            return self.conns[i].recv()
        except (EOFError, ConnectionResetError) as exc:
            raise self._died(i) from exc

    def _died(self, i: int) -> WorkerError:
        proc = self.procs[i]
        proc.join(timeout=5)
        msg = (
            f"worker {i} (pid {proc.pid}) died (exit code {proc.exitcode}): its env crashed "
            "(see the traceback it printed above) or the process was killed"
        )
        return WorkerError(msg)

    def poll(self, timeout: float | None = None) -> list[tuple[int, Any]]:
        """Results of the workers that have finished their step: [(i, (obs, r, term, trunc, info))]."""
        ready = wait([c for c, b in zip(self.conns, self._busy, strict=True) if b], timeout)
        out = []
        for c in ready:
            i = self.conns.index(c)  # type: ignore[arg-type]
            self._busy[i] = False
            out.append((i, self._recv(i)))
        return out

    def step(self, actions: np.ndarray | list[int]) -> list[Any]:
        for i, a in enumerate(actions):
            self.send(i, a)
        results: dict[int, Any] = {}
        while len(results) < self.n:
            results.update(self.poll())
        return [results[i] for i in range(self.n)]

    def call(self, name: str, *args: Any) -> list[Any]:
        for i in range(self.n):
            self._send(i, ("call", (name, args)))
        return [self._recv(i) for i in range(self.n)]

    def close(self) -> None:
        for c in self.conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                c.send(("close", None))
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
        self.conns, self.procs = [], []

    def __enter__(self) -> ProcessVectorEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EnvFactory:
    """A picklable recipe for a PatrolEnv (scenario path + settings)."""

    def __init__(self, scenario: str, **settings: Any) -> None:
        self.scenario = scenario
        self.settings = settings

    def __call__(self) -> Any:
        from patrol_sim.env import PatrolEnv

        return PatrolEnv(self.scenario, **self.settings)
