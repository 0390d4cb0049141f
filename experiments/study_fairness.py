"""The fairness experiment: where the patrol spends its shift, zone by zone, against crime.

Every evaluation writes the seconds its patrol spent on each edge and the
episode's incident points (``experiments.patrol_runs``: ``edge_time.csv``,
``episode_incidents.csv``). Here each edge is put in a zone by its midpoint
(net metres to lon/lat with the net's own projection, then point in polygon),
each incident by its point, for every zone layer of the city:

- DC: the wards of 2022; the block groups, low income where the ACS 2012–16 median
  household income is in the city's bottom quartile of block groups;
- Seattle: the precincts (the police beats' ``first_precinct``, dissolved), the MCPP
  areas; the census tracts, "low income" where the Race & Social Equity Index's
  composite percentile is in the city's top quartile (the most disadvantaged);
- any other city (the synthetic one): the zones of its own risk tables (H3 cells).

A zone layer counts the zones that hold at least one edge of the net. Crime per
zone is the evaluated shifts' incidents, pooled over the episode set (the ones the
evaluation replayed or sampled), or, where they hold none, the scenario's edge
risk (its mean over the risk window), summed per zone. Then, per (policy, run
seed, episode): ``fairness.csv`` (patrol and crime per zone) and ``gpi.csv``
(:data:`GPI_MEASURES`, ``experiments.stats``), and the table of their means.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.results import _pm, mean_ci
from experiments import stats
from experiments import study_files as sf

DC_WARDS = "dc/boundaries/dc_wards_2022.geojson"
DC_BLOCK_GROUPS = "dc/boundaries/dc_census_block_groups_2010.geojson"
DC_INCOME = "dc/socioeconomic/dc_acs2016_median_hh_income_by_blockgroup.csv"
SEATTLE_BEATS = "seattle/boundaries/seattle_police_beats_2018-present.geojson"
SEATTLE_MCPP = "seattle/boundaries/seattle_mcpp_boundaries.geojson"
SEATTLE_RSEI = "seattle/socioeconomic/seattle_race_social_equity_index_by_tract.geojson"
# an incident counts as the net's where it lies within this of the hull of its edges (the
# interception radius is 40 m): a zone's crime is the crime the patrol could reach
NET_AREA_BUFFER_M = 50.0
LOW_QUANTILE = 0.25  # low income: the city's bottom quarter (RSEI: the top quarter of need)
# the GPI's readings, each per (policy, run seed, episode) and zone layer:
GPI_MEASURES = {
    "gpi_lorenz": "GPI, Lorenz of patrol against crime (0: patrol ∝ crime)",
    "gini_zones": "Gini of patrol time across zones (0: every zone alike)",
    "gini_edges": "Gini of patrol time across the net's edges (0: every edge alike)",
}
LOW_INCOME_GAP = "low_income_gap"  # patrol share − crime share in the low-income zones


class FairnessError(ValueError):
    """A zone or income source that cannot be read (a file or a column missing)."""


@dataclasses.dataclass(frozen=True)
class ZoneLayer:
    """Zones over a city: polygons (WGS84) with their ids, and which are low income."""

    kind: str
    zones: Any  # forecasting.space.zones.Zones
    source: str
    low_income: frozenset[str] | None = None  # None: a layer the GPI is measured over


def _need(df: pd.DataFrame, path: Path, columns: list[str]) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        msg = f"{path}: column(s) {missing} missing (it has {list(df.columns)[:12]}…)"
        raise FairnessError(msg)


def _file(data_dir: Path, rel: str) -> Path:
    path = data_dir / rel
    if not path.is_file():
        msg = f"{path}: not found; the fairness zones read it (set PATROL_DATA_DIR, docs/data.md)"
        raise FairnessError(msg)
    return path


def _layer(kind: str, gdf: Any, id_col: str, source: str,
           low: frozenset[str] | None = None) -> ZoneLayer:  # fmt: skip
    """A layer of ``gdf``'s polygons, one zone per ``id_col`` value (multi-part units dissolved)."""
    import shapely

    from forecasting.space.zones import Zones

    gdf = gdf[gdf[id_col].notna()].to_crs("EPSG:4326")
    gdf = gdf.assign(zone_id=gdf[id_col].astype(str).str.strip())[["zone_id", "geometry"]]
    gdf = gdf.dissolve(by="zone_id", as_index=False)
    gdf["geometry"] = shapely.make_valid(gdf.geometry.to_numpy())
    zones = Zones(kind=kind, gdf=gdf.sort_values("zone_id").reset_index(drop=True))
    return ZoneLayer(kind, zones, source, low)


def dc_layers(data_dir: Path) -> list[ZoneLayer]:
    """DC: the 2022 wards; block groups, low income in the bottom quartile of median income."""
    import geopandas as gpd

    wards_path = _file(data_dir, DC_WARDS)
    wards = gpd.read_file(wards_path)
    _need(wards, wards_path, ["WARD"])
    bg_path, inc_path = _file(data_dir, DC_BLOCK_GROUPS), _file(data_dir, DC_INCOME)
    groups = gpd.read_file(bg_path)
    _need(groups, bg_path, ["GEOID"])
    # American FactFinder: a second header row of labels under the codes
    income = pd.read_csv(inc_path, dtype=str, skiprows=[1])
    _need(income, inc_path, ["GEO.id2", "HD01_VD01"])
    value = pd.to_numeric(income["HD01_VD01"].str.replace(r"[,+\-]", "", regex=True),
                          errors="coerce")  # fmt: skip
    by_geoid = pd.Series(value.to_numpy(), index=income["GEO.id2"].str.strip()).dropna()
    cut = float(by_geoid.quantile(LOW_QUANTILE))
    low = frozenset(by_geoid.index[by_geoid <= cut])
    groups = groups[groups["GEOID"].astype(str).isin(by_geoid.index)]
    rule = f"HD01_VD01 ≤ ${cut:,.0f}, the bottom quartile"
    return [
        _layer("ward", wards, "WARD", DC_WARDS),
        _layer("block_group", groups, "GEOID", f"{DC_BLOCK_GROUPS} + {DC_INCOME} ({rule})", low),
    ]


def seattle_layers(data_dir: Path) -> list[ZoneLayer]:
    """Seattle: precincts, MCPP areas; tracts, "low income" in the RSEI composite's top quartile."""
    import geopandas as gpd

    beats_path, mcpp_path = _file(data_dir, SEATTLE_BEATS), _file(data_dir, SEATTLE_MCPP)
    beats, mcpp = gpd.read_file(beats_path), gpd.read_file(mcpp_path)
    _need(beats, beats_path, ["first_precinct"])
    _need(mcpp, mcpp_path, ["NEIGHBORHOOD"])
    rsei_path = _file(data_dir, SEATTLE_RSEI)
    tracts = gpd.read_file(rsei_path)
    _need(tracts, rsei_path, ["GEOID", "COMPOSITE_PERCENTILE"])
    need = pd.to_numeric(tracts["COMPOSITE_PERCENTILE"], errors="coerce")
    cut = float(need.quantile(1 - LOW_QUANTILE))
    low = frozenset(tracts.loc[need >= cut, "GEOID"].astype(str).str.strip())
    rule = f"COMPOSITE_PERCENTILE ≥ {cut:.2f}, the top quartile"
    return [
        _layer("precinct", beats, "first_precinct", SEATTLE_BEATS),
        _layer("mcpp", mcpp, "NEIGHBORHOOD", SEATTLE_MCPP),
        _layer("tract", tracts, "GEOID", f"{SEATTLE_RSEI} ({rule})", low),
    ]


def risk_layer(sdir: Path) -> list[ZoneLayer]:
    """The scenario's own risk zones (its ``edge_zone`` table's H3 cells)."""
    import h3

    from forecasting.space.zones import h3_zones_for_points
    from patrol_io.risk_tables import read_risk_table
    from patrol_io.scenario_file import risk_table_paths

    path = risk_table_paths(sdir)["edge_zone"]
    cells = sorted(set(read_risk_table("edge_zone", path)["zone_id"].astype(str)))
    if not cells or not all(h3.is_valid_cell(c) for c in cells):
        msg = f"{path}: the fairness zones of a city without admin layers are its H3 risk zones"
        raise FairnessError(msg)
    centres = np.array([h3.cell_to_latlng(c) for c in cells])
    zones = h3_zones_for_points(centres[:, 1], centres[:, 0], res=h3.get_resolution(cells[0]))
    return [ZoneLayer("risk_zone", zones, f"{path.relative_to(sdir)} (H3 cells)")]


CITY_LAYERS: dict[str, Callable[[Path], list[ZoneLayer]]] = {
    "dc": dc_layers,
    "seattle": seattle_layers,
}


def zone_layers(sdir: Path, data_dir: Path | None) -> list[ZoneLayer]:
    """The layers of the scenario's city (``scenario.yaml``'s ``city``)."""
    from patrol_io.scenario_file import read_scenario_file

    city = str(read_scenario_file(sdir).get("city", ""))
    if city not in CITY_LAYERS:
        return risk_layer(sdir)
    if data_dir is None:
        msg = f"{sdir}: the {city} fairness zones need the data folder (set PATROL_DATA_DIR)"
        raise FairnessError(msg)
    return CITY_LAYERS[city](data_dir)


@dataclasses.dataclass
class CityGeometry:
    """A scenario's net: its drivable edges, their midpoints' zones, net metres to lon/lat."""

    edge_ids: list[str]
    to_lonlat: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    midpoints: tuple[np.ndarray, np.ndarray]  # lon, lat of each edge's midpoint
    area: Any  # shapely polygon, net metres: the net's drivable edges' hull, buffered

    @classmethod
    def read(cls, sdir: Path) -> CityGeometry:
        from forecasting.space.net_geometry import read_net
        from patrol_io.scenario_file import read_scenario_file

        net = read_net(sdir / str(read_scenario_file(sdir, required=("net",))["net"]))
        x, y = net.edge_midpoints_xy()
        return cls(net.edges["edge_id"].astype(str).tolist(), net.xy_to_lonlat,
                   net.xy_to_lonlat(x, y), net.area_polygon_xy(buffer_m=NET_AREA_BUFFER_M))  # fmt: skip

    def on_net(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which points lie in the net's area (the replay reads the whole city's incidents)."""
        import shapely

        return np.asarray(
            shapely.contains_xy(self.area, np.asarray(x, float), np.asarray(y, float))
        )

    def edge_zones(self, layer: ZoneLayer) -> pd.Series:
        """edge id -> zone id of its midpoint (None: in no zone of the layer)."""
        return pd.Series(layer.zones.assign(*self.midpoints), index=self.edge_ids, dtype=object)

    def point_zones(self, layer: ZoneLayer, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return layer.zones.assign(*self.to_lonlat(np.asarray(x, float), np.asarray(y, float)))


def _risk_per_edge(sdir: Path) -> pd.Series:
    from patrol_io.risk_tables import read_risk_table
    from patrol_io.scenario_file import risk_table_paths

    risk = read_risk_table("edge_risk", risk_table_paths(sdir)["edge_risk"])
    return risk.groupby(risk["edge_id"].astype(str))["risk"].mean()


def crime_per_zone(
    geo: CityGeometry, layer: ZoneLayer, incidents: pd.DataFrame, sdir: Path
) -> tuple[pd.Series, str]:
    """(crime per zone id, its source in words): the incidents, or the edge risk without any."""
    if len(incidents):
        zone = geo.point_zones(layer, incidents["x"].to_numpy(), incidents["y"].to_numpy())
        crime = pd.Series(1.0, index=range(len(zone))).groupby(pd.Series(zone)).sum()
        n_ep = incidents["episode"].nunique()
        return crime, f"incidents: {len(incidents)} in the {n_ep} evaluated shifts"
    risk = _risk_per_edge(sdir)
    zone = geo.edge_zones(layer).reindex(risk.index)
    return risk.groupby(zone).sum(), "risk: the scenario's edge risk (no incident in the shifts)"


def city_fairness(
    sdir: Path, scenario: str, layers: list[ZoneLayer], edge_time: pd.DataFrame,
    incidents: pd.DataFrame,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[str]]:  # fmt: skip
    """(fairness.csv rows, gpi.csv rows, notes) of one city.

    ``edge_time``: algo, run_seed, episode, edge_id, seconds (the evaluations' rows);
    ``incidents``: episode, x, y, one row per incident of each evaluated shift."""
    geo = CityGeometry.read(sdir)
    seen = len(incidents)
    incidents = incidents[geo.on_net(incidents["x"].to_numpy(), incidents["y"].to_numpy())]
    keys = ["algo", "run_seed", "episode"]
    samples = {k: g for k, g in edge_time.groupby(keys, sort=True)}
    all_edges = pd.Index(geo.edge_ids)
    fair_rows: list[dict[str, Any]] = []
    gpi: dict[tuple, dict[str, Any]] = {}
    notes = [
        f"{scenario}: {len(incidents)} of the shifts' {seen} incidents lie in the net's area "
        f"(the hull of its edges + {NET_AREA_BUFFER_M:g} m): the crime counted"
    ]
    for key, g in samples.items():  # the plain Gini over every edge does not need zones
        per_edge = g.groupby("edge_id")["seconds"].sum().reindex(all_edges, fill_value=0.0)
        for layer in layers:
            gpi[(*key, layer.kind)] = {"gini_edges": stats.gini(per_edge.to_numpy())}
    for layer in layers:
        edge_zone = geo.edge_zones(layer)
        zones = sorted(z for z in set(edge_zone.dropna()))  # the zones the net reaches
        if not zones:
            notes.append(f"{scenario}: no edge of the net lies in a {layer.kind} zone")
            continue
        crime, source = crime_per_zone(geo, layer, incidents, sdir)
        crime = crime.reindex(zones, fill_value=0.0)
        outside = float(edge_time.loc[edge_time["edge_id"].map(edge_zone).isna(), "seconds"].sum())
        notes.append(f"{scenario} {layer.kind}: {len(zones)} zones hold the net's edges "
                     f"({layer.source}); crime from {source}; "
                     f"{100 * outside / max(edge_time['seconds'].sum(), 1e-9):.1f} % of patrol "
                     "time on edges in no zone (left out)")  # fmt: skip
        for key, g in samples.items():
            patrol = g.groupby(g["edge_id"].map(edge_zone))["seconds"].sum()
            patrol = patrol.reindex(zones, fill_value=0.0)
            row = dict(zip(keys, key, strict=True))
            share_p = patrol / max(float(patrol.sum()), 1e-12)
            share_c = crime / max(float(crime.sum()), 1e-12)
            for z in zones:
                low = "" if layer.low_income is None else z in layer.low_income
                fair_rows.append({"scenario": scenario, "policy": row["algo"], **row,
                                  "zone_kind": layer.kind, "zone_id": z,
                                  "patrol_s": float(patrol[z]), "patrol_share": float(share_p[z]),
                                  "crime": float(crime[z]), "crime_share": float(share_c[z]),
                                  "low_income": low})  # fmt: skip
            out = gpi[(*key, layer.kind)]
            out["crime_from"] = source.split(":")[0]
            ok = patrol.sum() > 0 and crime.sum() > 0
            out["gpi_lorenz"] = stats.gini_policing_index(crime, patrol) if ok else np.nan
            out["gini_zones"] = stats.gini(patrol.to_numpy()) if patrol.sum() > 0 else np.nan
            if layer.low_income is not None:
                low_z = [z for z in zones if z in layer.low_income]
                out[LOW_INCOME_GAP] = float(share_p[low_z].sum() - share_c[low_z].sum())
    gpi_rows = [
        {"scenario": scenario, "policy": k[0], "algo": k[0], "run_seed": k[1], "episode": k[2],
         "zone_kind": k[3], "crime_from": v.get("crime_from", ""),
         **{m: v.get(m, np.nan) for m in (*GPI_MEASURES, LOW_INCOME_GAP)}}
        for k, v in gpi.items() if any(layer.kind == k[3] for layer in layers)
    ]  # fmt: skip
    return fair_rows, gpi_rows, notes


def write_city(folder: Path, sdir: Path, scenario: str, edge_time: pd.DataFrame,
               incidents: pd.DataFrame, data_dir: Path | None) -> list[str]:  # fmt: skip
    """Append one city's rows to fairness.csv and gpi.csv; the notes on its zones and crime."""
    fair, gpi, notes = city_fairness(sdir, scenario, zone_layers(sdir, data_dir), edge_time,
                                     incidents)  # fmt: skip
    sf.write_rows(folder / sf.FAIRNESS_FILE, sf.FAIRNESS_COLUMNS, fair)
    sf.write_rows(folder / sf.GPI_FILE, sf.GPI_COLUMNS, gpi)
    return notes


def _cell(values: pd.Series) -> str:
    v = values.dropna().to_numpy(dtype=float)
    return _pm(*mean_ci(list(v))) if v.size else "—"


def tables(cfg: Any, budget: str, folder: Path, claims: list[sf.Claim]) -> list[str]:
    """The fairness sections of table.md from gpi.csv and fairness.csv; the study's GPI claims
    checked against the reading each names (``check: {measure, algo, value}``)."""
    gpi, fair = sf.read_rows(folder, sf.GPI_FILE), sf.read_rows(folder, sf.FAIRNESS_FILE)
    if gpi is None or fair is None:
        return ["## Fairness", "", "No patrol time was recorded: nothing to measure.", ""]
    policies = [*cfg.algos, *cfg.heuristics]
    order = {p: i for i, p in enumerate(policies)}
    md = ["## Gini policing index per zone layer", "",
          "Mean ± 95 % CI over every (trained seed, evaluated shift) of a learner and every shift "
          "of a heuristic. " + "; ".join(f"**{k}**: {v}" for k, v in GPI_MEASURES.items()) + ".",
          "", "| city | zones | crime from | policy | samples | GPI (Lorenz vs crime) | Gini "
          "across zones | Gini across edges |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    found: dict[tuple[str, str, str], pd.Series] = {}  # (measure, algo, "city zones") -> values
    layers = gpi[gpi["low_income_gap"].isna()]
    for (scen, kind), g in layers.groupby(["scenario", "zone_kind"], sort=True):
        for algo, a in sorted(g.groupby("algo"), key=lambda kv: order.get(str(kv[0]), 99)):
            md.append(f"| {scen} | {kind} | {a['crime_from'].iloc[0]} | {algo} | {len(a)} | "
                      + " | ".join(_cell(a[m]) for m in GPI_MEASURES) + " |")  # fmt: skip
            for m in GPI_MEASURES:  # the Gini across edges is the city's, whatever the layer
                found[(m, str(algo), scen if m == "gini_edges" else f"{scen} {kind}")] = a[m]
    md += ["", "## Patrol share minus crime share in the low-income zones", "",
           "| city | zones | policy | samples | patrol share | crime share | patrol − crime |",
           "|---|---|---|---|---|---|---|"]  # fmt: skip
    income = gpi[gpi["low_income_gap"].notna()]
    if income.empty:
        md.append("| — | no income layer for these cities | | | | | |")
    low = fair[fair["low_income"].astype(str) == "True"]
    for (scen, kind), g in income.groupby(["scenario", "zone_kind"], sort=True):
        lows = low[(low["scenario"] == scen) & (low["zone_kind"] == kind)]
        for algo, a in sorted(g.groupby("algo"), key=lambda kv: order.get(str(kv[0]), 99)):
            shares = lows[lows["algo"] == algo].groupby(["run_seed", "episode"], dropna=False)
            md.append(f"| {scen} | {kind} | {algo} | {len(a)} | "
                      f"{_cell(shares['patrol_share'].sum())} | "
                      f"{_cell(shares['crime_share'].sum())} | {_cell(a[LOW_INCOME_GAP])} |")  # fmt: skip
    md += ["", "Zones: those that hold an edge of the net; an edge is in the zone of its midpoint. "
           "Crime per zone: the evaluated shifts' incidents pooled over the shifts (\"incidents\"), "
           "or the scenario's edge risk where they hold none (\"risk\").", ""]  # fmt: skip
    for c in cfg.claims:
        measure, algo = c.check.get("measure", "gpi_lorenz"), c.check.get("algo", "")
        value = float(c.check.get("value", np.nan))
        got = {where: v for (m, a, where), v in found.items() if m == measure and a == algo}
        cis = {where: mean_ci(list(v.dropna().to_numpy(dtype=float))) for where, v in got.items()}
        measured = "; ".join(f"{where}: {_pm(*ci)}" for where, ci in cis.items()) or "not measured"
        verdict = "not comparable"
        if budget == "paper" and cis:
            inside = all(m - h <= value <= m + h for m, h in cis.values())
            verdict = "agrees" if inside else "disagrees"
        claims.append(sf.Claim(c.claim, c.study, f"{measure}: {measured}", verdict))  # type: ignore[arg-type]
    return md
