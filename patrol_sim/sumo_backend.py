"""One SUMO simulation per environment, through libsumo (default) or TraCI.

libsumo runs in-process and is one simulation per process, so a second env in
the same process is refused with a clear message (use separate processes:
patrol_sim.parallel). TraCI talks to a SUMO (or sumo-gui) subprocess over a
socket: slower, but it lets a person watch a policy. Reset uses ``load``, so
the SUMO process is started once per env, not once per episode.
"""

from __future__ import annotations

import itertools
import os
from typing import TYPE_CHECKING, Any

from patrol_io.sumo_home import binary, ensure_sumo_env

if TYPE_CHECKING:
    from patrol_sim.scenario import Scenario

_LIBSUMO_IN_USE = False
_labels = itertools.count()


class BackendError(RuntimeError):
    """SUMO could not be started or driven."""


class SumoBackend:
    def __init__(self, kind: str = "libsumo", *, gui: bool = False) -> None:
        if kind not in ("libsumo", "traci"):
            raise ValueError(f"backend must be 'libsumo' or 'traci', not {kind!r}")
        if gui and kind != "traci":
            raise ValueError("sumo-gui needs backend='traci'")
        self.kind = kind
        self.gui = gui
        self.conn: Any = None
        self.step: Any = None  # one SUMO step (the fastest call the backend has)
        self.starts = 0
        self.loads = 0
        self._label = f"patrol{os.getpid()}_{next(_labels)}"

    def start_or_load(self, args: list[str]) -> None:
        """Start SUMO on the first call, ``load`` new args (same process) afterwards."""
        if self.conn is not None:
            self.conn.load(args)
            self.loads += 1
            return
        ensure_sumo_env()
        global _LIBSUMO_IN_USE
        if self.kind == "libsumo":
            if _LIBSUMO_IN_USE:
                msg = (
                    "libsumo runs one simulation per process and another env holds it: close it, "
                    "use backend='traci', or run envs in separate processes (patrol_sim.parallel)"
                )
                raise BackendError(msg)
            import libsumo

            libsumo.start([binary("sumo"), *args])
            _LIBSUMO_IN_USE = True
            self.conn = libsumo
            # libsumo.simulationStep wraps the step to run TraCI step listeners, which
            # the env never adds; the step itself saves ~3 µs of every SUMO step
            self.step = getattr(libsumo, "_libsumo_step", libsumo.simulationStep)
        else:
            import traci

            exe = binary("sumo-gui" if self.gui else "sumo")
            extra = ["--start", "--quit-on-end"] if self.gui else []
            traci.start([exe, *args, *extra], label=self._label)
            self.conn = traci.getConnection(self._label)
            self.step = self.conn.simulationStep
        self.starts += 1

    @property
    def exception(self) -> type[Exception]:
        if self.kind == "libsumo":
            import libsumo

            return libsumo.TraCIException
        import traci

        return traci.TraCIException

    def close(self) -> None:
        global _LIBSUMO_IN_USE
        if self.conn is None:
            return
        try:
            self.conn.close()
        finally:
            if self.kind == "libsumo":
                _LIBSUMO_IN_USE = False
            self.conn = None


def episode_sumo_args(sc: Scenario, *, begin: float, end: float, seed: int) -> list[str]:
    """SUMO options of an episode (and of a traffic recording, so both run alike)."""
    return [
        "-c", str(sc.sumocfg),
        "--begin", str(int(begin)),
        "--end", str(int(end)),
        "--seed", str(seed),
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
        "--time-to-teleport", str(sc.sim.get("time_to_teleport", 300)),
        "--step-length", str(sc.sim.get("step_length", 1.0)),
        "--ignore-route-errors", "true",
    ]  # fmt: skip
