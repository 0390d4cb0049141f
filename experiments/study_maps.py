"""One interactive map per city (pan, zoom, hover): a self-contained HTML file with plotly.js inlined.

Drawn in the network's projected metres, no tiles, so it opens offline; from the
folder's edges.csv, paths.csv and incidents.csv (``experiments.study_files``):
roads coloured by their mean shift risk, the patrol path, the intercepted and
the missed incidents.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from experiments import study_files as sf

MAPS_SUBDIR = "maps"
RISK_BANDS = 7  # roads are drawn as this many traces, one colour per risk quantile band
RISK_COLOURS = ["#fcfdbf", "#fec287", "#fb8761", "#e45a31", "#b73779", "#721f81", "#2c115f"]


def _lines(shapes: pd.Series) -> tuple[list[float | None], list[float | None]]:
    """Polylines as one x and one y list, separated by None (one plotly trace)."""
    xs: list[float | None] = []
    ys: list[float | None] = []
    for s in shapes:
        for p in s.split(";"):
            x, y = p.split()
            xs.append(float(x))
            ys.append(float(y))
        xs.append(None)
        ys.append(None)
    return xs, ys


def interactive_map(
    edges: pd.DataFrame, path: pd.DataFrame, incidents: pd.DataFrame, out: Path, *, title: str
) -> Path:
    """Write ``out`` (HTML, plotly.js inlined): roads by risk band, the path, the incidents."""
    import plotly.graph_objects as go

    fig = go.Figure()
    risk = edges["risk"].to_numpy(float)
    edges_q = np.quantile(risk, np.linspace(0, 1, RISK_BANDS + 1))
    band = np.clip(np.searchsorted(edges_q, risk, side="right") - 1, 0, RISK_BANDS - 1)
    for b in range(RISK_BANDS):
        sel = edges[band == b]
        if sel.empty:
            continue
        xs, ys = _lines(sel["shape"])
        fig.add_trace(go.Scatter(
            x=xs, y=ys, mode="lines", line={"color": RISK_COLOURS[b], "width": 2 + b * 0.6},
            name=f"roads, risk {edges_q[b]:.3g}–{edges_q[b + 1]:.3g}", hoverinfo="name",
        ))  # fmt: skip
    fig.add_trace(go.Scatter(
        x=path["x"], y=path["y"], mode="lines", line={"color": "#1f6feb", "width": 2},
        name=f"patrol path ({path['policy'].iloc[0]}, {path['date'].iloc[0]})",
        text=[f"{t:.2f} h into the shift" for t in path["t_h"]], hoverinfo="text+name",
    ))  # fmt: skip
    caught = incidents["intercepted"].astype(str).str.lower() == "true"
    for sel, name, marker in (
        (incidents[~caught], "incident missed", {"symbol": "x", "size": 8, "color": "#b00000"}),
        (incidents[caught], "incident intercepted",
         {"symbol": "star", "size": 13, "color": "lime", "line": {"color": "black", "width": 1}}),
    ):  # fmt: skip
        fig.add_trace(go.Scatter(
            x=sel["x"], y=sel["y"], mode="markers", marker=marker, name=f"{name} ({len(sel)})",
            text=[f"{t:.2f} h into the shift" for t in sel["t_h"]], hoverinfo="text+name",
        ))  # fmt: skip
    fig.update_layout(
        title=title, template="plotly_white", height=720, legend={"orientation": "h", "y": -0.08},
        xaxis={"title": "x (m)", "scaleanchor": "y", "scaleratio": 1}, yaxis={"title": "y (m)"},
        margin={"l": 50, "r": 20, "t": 50, "b": 40},
    )  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(out, include_plotlyjs=True, full_html=True, config={"scrollZoom": True})
    return out


def maps_for(folder: str | Path) -> list[sf.Figure]:
    """One interactive map per city with a recorded shift; empty where the files are missing."""
    from experiments.study_figures import map_shift

    folder = Path(folder)
    edges, paths = sf.read_rows(folder, sf.EDGES_FILE), sf.read_rows(folder, sf.PATHS_FILE)
    incidents = sf.read_rows(folder, sf.INCIDENTS_FILE)
    if edges is None or paths is None:
        return []
    if incidents is None:
        incidents = pd.DataFrame(columns=sf.INCIDENT_COLUMNS)
    episodes = sf.read_rows(folder, sf.EPISODES_FILE)
    maps = []
    for scen in sorted(set(paths["scenario"]) & set(edges["scenario"])):
        shift = map_shift(paths, episodes, scen)
        key = shift.iloc[0]
        inc = incidents[(incidents["scenario"] == scen) & (incidents["policy"] == key["policy"])
                        & (incidents["run_seed"] == key["run_seed"])
                        & (incidents["date"] == key["date"])]  # fmt: skip
        rel = f"{MAPS_SUBDIR}/map_{scen}.html"
        title = f"{scen}: {key['policy']} patrol on {key['date']}"
        interactive_map(edges[edges["scenario"] == scen], shift, inc, folder / rel, title=title)
        maps.append(sf.Figure(path=rel, caption=f"{title}: pan and zoom (scroll), hover for "
                              "times; roads coloured by mean shift risk."))  # fmt: skip
    return maps
