"""Where data, runs and builds live (DESIGN.md "Contracts": Paths)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def data_dir(
    explicit: str | os.PathLike[str] | None = None, *, required: bool = False
) -> Path | None:
    """Real data: ``--data-dir``, else ``$PATROL_DATA_DIR``, else ``../shared/data`` if present."""
    if explicit:
        path = Path(explicit)
    elif os.environ.get("PATROL_DATA_DIR"):
        path = Path(os.environ["PATROL_DATA_DIR"])
    else:
        candidates = [Path.cwd().parent / "shared" / "data", REPO_ROOT.parent / "shared" / "data"]
        path = next((c for c in candidates if c.is_dir()), candidates[0])
    if not path.is_dir():
        if required:
            msg = (
                f"data directory {path} does not exist: pass --data-dir, set "
                "PATROL_DATA_DIR, or fetch the public sources with `patrol data download`"
            )
            raise FileNotFoundError(msg)
        return None
    return path.resolve()


def build_dir(explicit: str | os.PathLike[str] | None = None) -> Path:
    return Path(explicit) if explicit else Path("build")


def scenario_dir(name: str, build: str | os.PathLike[str] | None = None) -> Path:
    return build_dir(build) / "scenarios" / name
