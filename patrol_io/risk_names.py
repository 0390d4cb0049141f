"""The risk tables' names: their kinds, key and value columns, file names, and their error.

Split from :mod:`patrol_io.risk_tables` (which reads and writes them with
pandas and pyarrow) so that scenario.yaml's reader, and every command line that
only resolves a scenario folder, loads none of that.
"""

from __future__ import annotations

from pathlib import Path

KEYS = {"zone_risk": "zone_id", "edge_zone": "edge_id", "edge_risk": "edge_id"}
COLUMNS = {
    "zone_risk": ("zone_id", "hour_start", "risk"),
    "edge_zone": ("edge_id", "zone_id", "share"),
    "edge_risk": ("edge_id", "hour_start", "risk"),
}


def table_path(folder: str | Path, kind: str) -> Path:
    """Where table ``kind`` goes in a risk folder: ``<folder>/<kind>.parquet``."""
    if kind not in COLUMNS:
        msg = f"unknown risk table {kind!r}: one of {sorted(COLUMNS)}"
        raise RiskTableError(msg)
    return Path(folder) / f"{kind}.parquet"


class RiskTableError(ValueError):
    """A risk table that cannot be made or used (the message names the table and what to do)."""
