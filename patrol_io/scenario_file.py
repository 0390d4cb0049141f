"""``scenario.yaml``: the schema version, the one reader and the one writer (docs/scenario.md).

Every built scenario folder holds it beside its SUMO files. The network
builders write it, the environment and the risk stages read it; only this
module opens it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from patrol_io.risk_names import COLUMNS, table_path

SCENARIO_FILE = "scenario.yaml"
SCHEMA_VERSION = 1
RISK_DIR = "risk"
# Where a scenario's risk tables live (relative to its folder) unless scenario.yaml says otherwise.
DEFAULT_RISK_TABLES = {k: f"{RISK_DIR}/{table_path('.', k).name}" for k in COLUMNS}


class ScenarioError(ValueError):
    """A scenario folder is incomplete or inconsistent; the message lists each problem."""


def scenario_file(path: str | Path) -> Path:
    """``path`` itself when it names the file, else ``path/scenario.yaml``."""
    path = Path(path)
    return path if path.suffix in (".yaml", ".yml") and not path.is_dir() else path / SCENARIO_FILE


def is_built(folder: str | Path) -> bool:
    """Whether ``folder`` holds a built scenario (its scenario.yaml exists)."""
    return (Path(folder) / SCENARIO_FILE).is_file()


def read_scenario_file(path: str | Path, *, required: tuple[str, ...] = ()) -> dict[str, Any]:
    """The mapping in a scenario folder's (or the named) scenario.yaml; ``required`` keys checked."""
    path = scenario_file(path)
    if not path.exists():
        msg = (
            f"{path}: no {SCENARIO_FILE} here. Build the scenario first (`patrol nets build "
            "--scenario NAME`, or `patrol city add --osm FILE --name NAME …` for any city) or "
            "point to a built scenario folder."
        )
        raise ScenarioError(msg)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        msg = f"{path}: not valid YAML: {exc}"
        raise ScenarioError(msg) from exc
    if not isinstance(doc, dict):
        msg = f"{path}: expected a mapping at the top level"
        raise ScenarioError(msg)
    missing = [k for k in required if k not in doc]
    if missing:
        msg = f"{path}: missing keys: {', '.join(missing)}; see docs/scenario.md"
        raise ScenarioError(msg)
    return doc


def write_scenario_file(folder: str | Path, doc: dict[str, Any]) -> Path:
    """Write ``doc`` (with this schema version) as ``folder/scenario.yaml``, in the given key order."""
    path = Path(folder) / SCENARIO_FILE
    path.write_text(yaml.safe_dump({"schema_version": SCHEMA_VERSION, **doc}, sort_keys=False))
    return path


def risk_table_paths(
    folder: str | Path, doc: dict[str, Any] | None = None, *, defaults: bool = True
) -> dict[str, Path]:
    """Paths of the scenario's risk tables: its ``risk`` entries (over the defaults, if asked)."""
    folder = Path(folder)
    if doc is None:
        doc = read_scenario_file(folder)
    named = {**(DEFAULT_RISK_TABLES if defaults else {}), **(doc.get("risk") or {})}
    return {k: folder / str(v) for k, v in named.items()}
