"""Find SUMO from the `eclipse-sumo` wheel at run time (never at import).

Users need not set SUMO_HOME; netconvert needs PROJ_LIB to find proj.db
(this SUMO build does not read PROJ_DATA alone).
"""

from __future__ import annotations

import os
import subprocess
import sys
from functools import lru_cache
from pathlib import Path


class SumoNotFoundError(RuntimeError):
    """SUMO binaries could not be located."""


@lru_cache(maxsize=1)
def sumo_home() -> Path:
    env = os.environ.get("SUMO_HOME")
    if env and (Path(env) / "bin").is_dir():
        return Path(env)
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError as exc:  # pragma: no cover - install problem
        msg = "SUMO is not installed: run `make setup` (pip install eclipse-sumo==1.28.0)"
        raise SumoNotFoundError(msg) from exc
    return Path(sumo.SUMO_HOME)


def binary(name: str) -> str:
    """Path of a SUMO binary (`sumo`, `netconvert`, `netgenerate`, `duarouter`, …)."""
    path = sumo_home() / "bin" / name
    if not path.exists():
        msg = f"SUMO binary {name!r} not found under {path.parent}"
        raise SumoNotFoundError(msg)
    return str(path)


def tool(relpath: str) -> str:
    """Path of a SUMO python tool, e.g. ``randomTrips.py``."""
    path = sumo_home() / "tools" / relpath
    if not path.exists():
        msg = f"SUMO tool {relpath!r} not found under {path.parent}"
        raise SumoNotFoundError(msg)
    return str(path)


def sumo_env() -> dict[str, str]:
    """Environment for SUMO subprocesses: SUMO_HOME and PROJ_LIB set."""
    env = dict(os.environ)
    home = sumo_home()
    env["SUMO_HOME"] = str(home)
    env["PROJ_LIB"] = str(home / "data" / "proj")
    env.setdefault("PROJ_DATA", env["PROJ_LIB"])
    return env


def ensure_sumo_env() -> None:
    """Export SUMO_HOME/PROJ_LIB into this process (for libsumo/sumolib)."""
    for k, v in sumo_env().items():
        if k in ("SUMO_HOME", "PROJ_LIB", "PROJ_DATA"):
            os.environ[k] = v


class SumoToolError(RuntimeError):
    """A SUMO command-line tool failed; the message carries its stderr."""


def run_tool(args: list[str], *, what: str, cwd: str | Path | None = None) -> str:
    """Run a SUMO binary or python tool; raise with its stderr tail on failure."""
    cmd = list(args)
    if cmd[0].endswith(".py"):
        cmd = [sys.executable, *cmd]
    res = subprocess.run(cmd, capture_output=True, text=True, env=sumo_env(), cwd=cwd)
    if res.returncode != 0:
        tail = "\n".join((res.stderr or res.stdout).strip().splitlines()[-15:])
        msg = f"{what} failed (exit {res.returncode}): {' '.join(cmd[:3])} …\n{tail}"
        raise SumoToolError(msg)
    return res.stdout + res.stderr
