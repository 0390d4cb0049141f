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


def resolve_scenario(
    name_or_dir: str | os.PathLike[str], build: str | os.PathLike[str] | None = None
) -> Path:
    """A built scenario folder from a folder path or a scenario name (build/scenarios/<name>)."""
    p = Path(name_or_dir)
    folder = p if (p / "scenario.yaml").exists() else scenario_dir(str(name_or_dir), build)
    if not (folder / "scenario.yaml").exists():
        msg = (
            f"no built scenario at {folder} (scenario.yaml missing): run "
            f"`patrol nets build --scenario {p.name}` first"
        )
        raise FileNotFoundError(msg)
    return folder
