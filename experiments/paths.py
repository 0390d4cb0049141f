"""Where data, runs and builds live (docs/architecture.md, "Paths")."""

from __future__ import annotations

import os
from pathlib import Path

from patrol_io.data_dir import resolve_data_dir
from sumo_nets.recipes import scenario_folder


def data_dir(
    explicit: str | os.PathLike[str] | None = None, *, required: bool = False
) -> Path | None:
    """Real data: ``--data-dir``, else ``$PATROL_DATA_DIR``, else ``../shared/data`` if present."""
    return resolve_data_dir(explicit, required=required)


def scenario_dir(name: str, build: str | os.PathLike[str] | None = None) -> Path:
    """``<build>/scenarios/<name>`` (default build/), where `patrol nets build` puts it."""
    return scenario_folder(name, None if build is None else Path(build))


def resolve_scenario(
    name_or_dir: str | os.PathLike[str], build: str | os.PathLike[str] | None = None
) -> Path:
    """A built scenario folder from a folder path or a scenario name (build/scenarios/<name>)."""
    # here, not at the top: scenario_file loads the risk tables' pandas, and every CLI call
    # imports this module
    from patrol_io.scenario_file import SCENARIO_FILE, is_built

    p = Path(name_or_dir)
    folder = p if is_built(p) else scenario_dir(str(name_or_dir), build)
    if not is_built(folder):
        msg = (
            f"no built scenario at {folder} ({SCENARIO_FILE} missing): build it first, "
            f"`patrol nets build --scenario {p.name}` for a shipped recipe, or "
            f"`patrol city add --osm FILE --name {p.name} …` for a city from an OSM extract"
        )
        raise FileNotFoundError(msg)
    return folder
