"""H3 risk zones as SUMO polygons (``zones.poly.xml``), so sumo-gui shows them over the net.

The builders write the zones they know at build time; the risk stage
(``patrol data risk``, ``patrol forecast export``) rewrites the file from the
scenario's new risk tables, each zone filled by its mean risk over the
window (pale yellow to red, on a square-root scale), so what sumo-gui shows is
what the env uses. Zone ids that are not H3 cells (administrative zones) have
no hexagon to draw and are left out, and counted.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from patrol_io.risk_tables import read_risk_table
from patrol_io.scenario_file import read_scenario_file, risk_table_paths

POLY_FILE = "zones.poly.xml"
_LOW = np.array([255, 237, 160])  # pale yellow
_HIGH = np.array([189, 0, 38])  # dark red


def zone_polygons_xml(
    net: Any, cells: Iterable[str], *, risk: dict[str, float] | None = None, note: str = ""
) -> tuple[str, int]:
    """SUMO ``<poly>`` outlines of H3 ``cells`` in ``net``'s coordinates; cells not drawn.

    With ``risk`` (mean risk per cell) each hexagon is filled by its risk;
    without, outlines only.
    """
    import h3

    cells = sorted(set(cells))
    drawn = [c for c in cells if h3.is_valid_cell(c)]
    top = max((risk or {}).values(), default=0.0)
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f"<!-- {note or 'H3 zones over the network'}; for display only -->",
        "<additional>",
    ]
    for cell in drawn:
        ring = [net.convertLonLat2XY(lon, lat) for lat, lon in h3.cell_to_boundary(cell)]
        ring.append(ring[0])
        shape = " ".join(f"{x:.2f},{y:.2f}" for x, y in ring)
        if risk is None:
            style = 'color="128,128,128" fill="0" lineWidth="2"'
        else:
            r = float(risk.get(cell, 0.0))
            t = np.sqrt(r / top) if top > 0 else 0.0
            rgb = ",".join(str(int(v)) for v in np.round(_LOW + t * (_HIGH - _LOW)))
            style = f'color="{rgb},110" fill="1"'
        lines.append(
            f'    <poly id="zone_{cell}" type="zone" {style} layer="-1" shape="{shape}">'
            + (
                ""
                if risk is None
                else f'<param key="risk_mean" value="{risk.get(cell, 0.0):.6g}"/>'
            )
            + "</poly>"
        )
    lines.append("</additional>")
    return "\n".join(lines) + "\n", len(cells) - len(drawn)


def refresh_zone_polygons(
    scenario_dir: str | Path, *, written: str | Path | None = None
) -> dict[str, Any]:
    """Rewrite the scenario's zones.poly.xml from its edge_zone and zone_risk tables.

    ``written``: the zone_risk table a risk stage just wrote; the polygons are
    refreshed only when it is the one the scenario uses (the stage may have
    written elsewhere, ``--out-dir``). Returns what was done (``written``,
    path, zones drawn, zones without a hexagon, or why not).
    """
    import sumolib

    sdir = Path(scenario_dir)
    spec = read_scenario_file(sdir)
    if POLY_FILE not in (spec.get("additional") or []):
        return {"written": False, "why": f"{POLY_FILE} is not among the scenario's additional"}
    tables = risk_table_paths(sdir, spec)
    zone_risk_path = tables["zone_risk"]
    if written is not None and Path(written).resolve() != zone_risk_path.resolve():
        return {"written": False, "why": f"{written} is not the scenario's {zone_risk_path}"}
    edge_zone = read_risk_table("edge_zone", tables["edge_zone"])
    zone_risk = read_risk_table("zone_risk", zone_risk_path)
    mean = zone_risk.groupby(zone_risk["zone_id"].astype(str))["risk"].mean()
    zones = set(edge_zone["zone_id"].astype(str))
    net = sumolib.net.readNet(str(sdir / spec["net"]), withInternal=False)
    start = str(zone_risk["hour_start"].min())[:10]
    end = str(zone_risk["hour_start"].max())[:10]
    text, skipped = zone_polygons_xml(
        net,
        zones,
        risk={z: float(mean.get(z, 0.0)) for z in zones},
        note=f"H3 zones filled by mean risk {start}..{end} (zone_risk)",
    )
    out = sdir / POLY_FILE
    out.write_text(text)
    return {"written": True, "path": str(out), "zones": len(zones) - skipped, "not_h3": skipped}
