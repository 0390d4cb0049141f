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
from typing import Any

from patrol_io.sumo_home import binary, ensure_sumo_env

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
        else:
            import traci

            exe = binary("sumo-gui" if self.gui else "sumo")
            extra = ["--start", "--quit-on-end"] if self.gui else []
            traci.start([exe, *args, *extra], label=self._label)
            self.conn = traci.getConnection(self._label)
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
