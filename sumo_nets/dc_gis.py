"""Washington DC from DC's own street centerlines (recipe ``kind: dc_gis``).

No OSM extract of DC is at hand, so the network is built from
``dc/network/dc_street_blocks_citywide_crash2022.parquet`` (every street, one
line per block, no one-way field), with one-way direction and functional
class taken from ``dc/network/dc_ddot_major_roads_2016.geojson`` where a
block lies along a major-road segment, and speeds/lanes per class from the
recipe's ``types`` (docs/networks.md). Blocks become plain-XML nodes and
edges (``b<StreetID>`` along the digitised direction, ``-b<StreetID>``
against it), netconvert joins and projects them (UTM), and the largest
strongly connected part is kept. For ``dc-downtown`` the background traffic
is matched to DDOT's 2024 AADT counts.
"""

from __future__ import annotations

import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from patrol_io.sumo_home import binary, run_tool
from patrol_io.vehicle import PATROL_VCLASS
from sumo_nets import demand, osm, prune
from sumo_nets.assemble import assemble_scenario

BLOCKS_FILE = "dc/network/dc_street_blocks_citywide_crash2022.parquet"
MAJOR_FILE = "dc/network/dc_ddot_major_roads_2016.geojson"
AADT_FILE = "dc/network/dc_ddot_aadt_2024_downtown_segments.geojson"
UTM18N = "EPSG:32618"

# Documented defaults per class (the recipe's `types:` may override them).
DEFAULT_TYPES: dict[str, dict[str, Any]] = {
    # Interstates and DDOT "Other Freeway and Expressway": 55 mph.
    "dc.freeway": {"lanes": 3, "lanes_oneway": 3, "speed_mph": 55, "priority": 13},
    # DDOT principal arterials: DC's arterial limit is 25 mph.
    "dc.principal_arterial": {"lanes": 2, "lanes_oneway": 3, "speed_mph": 25, "priority": 10},
    # Every other street: DC's default limit on local streets is 20 mph (since 2020).
    "dc.local": {"lanes": 1, "lanes_oneway": 1, "speed_mph": 20, "priority": 5},
}
MPH = 0.44704  # m/s

# Tolerances (metres, UTM): ends closer than SNAP_M are one junction; a block
# lies along a major road when >= MATCH_SHARE of it is within MATCH_BUFFER_M.
SNAP_M = 1.0
ZERO_LENGTH_M = 1.0
DUPLICATE_M = 5.0
MATCH_BUFFER_M = 10.0
MATCH_SHARE = 0.6

NETCONVERT_DC_OPTIONS: tuple[str, ...] = (
    "--proj.utm",
    "--junctions.join",
    "--roundabouts.guess",
    "--tls.guess",
    "--tls.join",
    "--remove-edges.isolated",
    "--output.street-names",
)

DIRECTION_DIGITIZED = "One Way (Digitizing direction)"
DIRECTION_AGAINST = "One way (Against digitizing direction)"


class DcGisError(ValueError):
    """A DC GIS input file is missing or unusable."""


@dataclass
class Block:
    """One street block, ready to be one or two SUMO edges."""

    street_id: int
    name: str
    coords: list[tuple[float, float]]  # lon, lat along the digitised direction
    length_m: float
    edge_type: str = "dc.local"
    forward: bool = True  # an edge along the digitised direction
    backward: bool = True  # an edge against it
    major: dict[str, Any] | None = None  # the matched major-road segment
    class_from_street: bool = False  # typed by its street's other blocks, not its own match


def _require(data_dir: Path | None, rel: str, recipe_name: str) -> Path:
    if data_dir is None:
        msg = f"recipe {recipe_name} needs {rel}: pass --data-dir or set PATROL_DATA_DIR"
        raise FileNotFoundError(msg)
    path = Path(data_dir) / rel
    if not path.is_file():
        msg = f"recipe {recipe_name}: {path} is missing; the DC network is built from it"
        raise DcGisError(msg)
    return path


def _read_lines(path: Path, *, what: str) -> Any:
    import geopandas as gpd
    import shapely

    try:
        gdf = gpd.read_parquet(path) if path.suffix == ".parquet" else gpd.read_file(path)
    except Exception as exc:  # pyogrio/pyarrow raise many kinds
        msg = f"{path}: cannot read {what} ({exc}); expected GeoParquet/GeoJSON lines"
        raise DcGisError(msg) from exc
    if gdf.crs is None:
        gdf = gdf.set_crs("EPSG:4326")
    gdf = gdf.to_crs("EPSG:4326")
    gdf = gdf[gdf.geometry.notna() & ~gdf.geometry.is_empty].copy()
    gdf["geometry"] = shapely.force_2d(gdf.geometry.values)
    gdf = gdf.explode(index_parts=False).reset_index(drop=True)
    bad = gdf.geom_type != "LineString"
    if bad.any():
        msg = (
            f"{path}: {int(bad.sum())} features of {what} are not lines (first row {bad.idxmax()})"
        )
        raise DcGisError(msg)
    return gdf


def aadt_bbox(data_dir: Path | None, recipe_name: str) -> osm.Bbox:
    """The box of the downtown AADT segments file (W,S,E,N)."""
    gdf = _read_lines(_require(data_dir, AADT_FILE, recipe_name), what="AADT segments")
    w, s, e, n = (float(v) for v in gdf.total_bounds)
    return (w, s, e, n)


def load_blocks(path: Path, *, bbox: osm.Bbox | None) -> tuple[Any, dict[str, int]]:
    """Blocks (UTM) whose midpoint lies in the bbox; and counts of what was fixed."""
    import shapely

    gdf = _read_lines(path, what="street blocks")
    missing = [c for c in ("StreetID", "routename") if c not in gdf.columns]
    if missing:
        msg = f"{path}: columns {missing} missing; expected DC street blocks (StreetID, routename)"
        raise DcGisError(msg)
    if bbox is not None:
        mid = shapely.line_interpolate_point(gdf.geometry.values, 0.5, normalized=True)
        w, s, e, n = bbox
        inside = (
            (shapely.get_x(mid) >= w)
            & (shapely.get_x(mid) <= e)
            & (shapely.get_y(mid) >= s)
            & (shapely.get_y(mid) <= n)
        )
        gdf = gdf[inside].copy()
    if gdf.empty:
        where = ",".join(f"{v:.5f}" for v in bbox) if bbox else "anywhere"
        msg = f"{path}: no street blocks inside bbox {where} (W,S,E,N); check the bbox"
        raise DcGisError(msg)
    utm = gdf.to_crs(UTM18N)
    utm["lonlat"] = gdf.geometry.values
    return utm.reset_index(drop=True), {"blocks_in": len(utm)}


def match_major_roads(blocks: Any, major: Any) -> list[dict[str, Any] | None]:
    """For each block, the major-road segment it lies along (or None), with the direction.

    A block matches when >= MATCH_SHARE of its length is within
    MATCH_BUFFER_M of the segment; the best overlap wins. ``same_direction``
    says whether the block is digitised the way the segment is.
    """
    import geopandas as gpd

    major_utm = major.to_crs(UTM18N).reset_index(drop=True)
    buf = gpd.GeoDataFrame(
        {"m": np.arange(len(major_utm))},
        geometry=major_utm.geometry.buffer(MATCH_BUFFER_M, cap_style="flat"),
        crs=UTM18N,
    )
    pairs = gpd.sjoin(
        gpd.GeoDataFrame({"b": np.arange(len(blocks))}, geometry=blocks.geometry, crs=UTM18N),
        buf,
        predicate="intersects",
    )
    best: dict[int, tuple[float, int]] = {}
    for b, m in zip(pairs["b"].to_numpy(), pairs["m"].to_numpy(), strict=True):
        line = blocks.geometry.iloc[b]
        share = line.intersection(buf.geometry.iloc[m]).length / max(line.length, 1e-9)
        if share >= MATCH_SHARE and share > best.get(b, (0.0, -1))[0]:
            best[b] = (share, int(m))
    out: list[dict[str, Any] | None] = [None] * len(blocks)
    for b, (share, m) in best.items():
        line = blocks.geometry.iloc[b]
        mline = major_utm.geometry.iloc[m]
        coords = list(line.coords)
        from shapely.geometry import Point

        a = mline.project(Point(coords[0]))
        z = mline.project(Point(coords[-1]))
        row = major_utm.iloc[m]
        out[b] = {
            "roadwaysegid": int(row["ROADWAYSEGID"]),
            "directionality": str(row["DIRECTIONALITY"]),
            "functional_class": str(row["FUNCTIONALCLASS"]),
            "same_direction": bool(z >= a),
            "share": round(share, 3),
        }
    return out


def _is_freeway_name(name: str) -> bool:
    n = name.upper()
    return n.startswith("INTERSTATE") or " FWY" in n or " EXPY" in n


def blocks_to_edges(blocks: Any, matches: list[dict[str, Any] | None]) -> list[Block]:
    """Type and direction of every block from its major-road match (or its name)."""
    out = []
    for i, row in enumerate(blocks.itertuples(index=False)):
        b = Block(
            street_id=int(row.StreetID),
            name=str(row.routename or ""),
            coords=[(float(x), float(y)) for x, y in row.lonlat.coords],
            length_m=float(row.geometry.length),
        )
        m = matches[i]
        if m is not None:
            b.major = m
            b.edge_type = (
                "dc.freeway" if "Freeway" in m["functional_class"] else "dc.principal_arterial"
            )
            travel_digitized = None
            if m["directionality"] == DIRECTION_DIGITIZED:
                travel_digitized = True
            elif m["directionality"] == DIRECTION_AGAINST:
                travel_digitized = False
            if travel_digitized is not None:
                along = travel_digitized == m["same_direction"]
                b.forward, b.backward = along, not along
        elif _is_freeway_name(b.name):
            b.edge_type = "dc.freeway"
        out.append(b)
    return out


def inherit_street_class(edges: list[Block], *, min_share: float) -> int:
    """Give a street's unmatched blocks its major class where most of it is major.

    The buffer match misses blocks of arterials where the 2016 major-road
    lines and the block centerlines part by more than MATCH_BUFFER_M (circles,
    split carriageways, realigned blocks): Massachusetts Ave NW had 3 of its 30
    blocks typed local, one lane, each a bottleneck. A block with no match of
    its own takes the class of its street (same ``routename``) when at least
    ``min_share`` of that street's blocks matched one class; it stays two-way
    (its direction is unknown). Returns the number of blocks retyped.
    """
    by_name: dict[str, Counter[str]] = {}
    for b in edges:
        if b.name:
            by_name.setdefault(b.name, Counter())[b.edge_type] += 1
    retyped = 0
    for b in edges:
        if b.major is not None or not b.name or b.edge_type != "dc.local":
            continue
        counts = by_name[b.name]
        cls, n = max(((t, c) for t, c in counts.items() if t != "dc.local"),
                     key=lambda tc: tc[1], default=("dc.local", 0))  # fmt: skip
        if cls != "dc.local" and n / sum(counts.values()) >= min_share:
            b.edge_type, b.class_from_street = cls, True
            retyped += 1
    return retyped


def _snap_nodes(blocks: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Node index of each block's start and end (ends within SNAP_M joined), node lon/lat."""
    import shapely
    from scipy.cluster.hierarchy import DisjointSet
    from scipy.spatial import cKDTree

    geoms = blocks.geometry.values
    starts = shapely.get_coordinates(shapely.get_point(geoms, 0))
    ends = shapely.get_coordinates(shapely.get_point(geoms, -1))
    pts = np.vstack([starts, ends])
    ll = blocks["lonlat"].values
    ll_pts = np.vstack(
        [
            shapely.get_coordinates(shapely.get_point(ll, 0)),
            shapely.get_coordinates(shapely.get_point(ll, -1)),
        ]
    )
    ds = DisjointSet(range(len(pts)))
    for i, j in cKDTree(pts).query_pairs(SNAP_M):
        ds.merge(int(i), int(j))
    roots: dict[int, int] = {}
    label = np.empty(len(pts), dtype=np.int64)
    for k in range(len(pts)):
        r = ds[k]
        label[k] = roots.setdefault(r, len(roots))
    lonlat = np.zeros((len(roots), 2))
    count = np.zeros(len(roots))
    np.add.at(lonlat, label, ll_pts)
    np.add.at(count, label, 1)
    lonlat /= count[:, None]
    n = len(blocks)
    return label[:n], label[n:], lonlat


def write_plain_xml(
    blocks: Any, edges: list[Block], tmp: Path, types: dict[str, dict[str, Any]]
) -> tuple[Path, Path, Path, dict[str, int]]:
    """nod.xml / edg.xml / typ.xml in lon/lat; fix zero-length, loops and duplicates."""
    from shapely.geometry import LineString

    start, end, lonlat = _snap_nodes(blocks)
    fixes: Counter[str] = Counter()
    node_lines = [
        f'    <node id="n{i}" x="{lon:.7f}" y="{lat:.7f}"/>' for i, (lon, lat) in enumerate(lonlat)
    ]
    extra_nodes: list[str] = []
    edge_lines: list[str] = []
    seen: dict[frozenset[int], list[LineString]] = {}
    for k, b in enumerate(edges):
        a, z = int(start[k]), int(end[k])
        geom = blocks.geometry.iloc[k]
        if b.length_m < ZERO_LENGTH_M:
            fixes["zero_length_removed"] += 1
            continue
        key = frozenset((a, z))
        if any(geom.hausdorff_distance(g) < DUPLICATE_M for g in seen.get(key, [])):
            fixes["duplicates_removed"] += 1
            continue
        seen.setdefault(key, []).append(geom)
        if a == z:
            # A loop (cul-de-sac circle): split at its middle so no edge starts where it ends.
            fixes["loops_split"] += 1
            mid = len(b.coords) // 2
            if len(b.coords) < 3:
                fixes["zero_length_removed"] += 1
                continue
            mid_id = f"m{b.street_id}"
            mx, my = b.coords[mid]
            extra_nodes.append(f'    <node id="{mid_id}" x="{mx:.7f}" y="{my:.7f}"/>')
            parts = [
                (f"n{a}", mid_id, b.coords[: mid + 1], "a"),
                (mid_id, f"n{z}", b.coords[mid:], "b"),
            ]
        else:
            parts = [(f"n{a}", f"n{z}", b.coords, "")]
        for frm, to, coords, suffix in parts:
            eid = f"b{b.street_id}{suffix}"
            t = types[b.edge_type]
            oneway = b.forward != b.backward
            lanes = t["lanes_oneway"] if oneway else t["lanes"]
            params = _params(b)
            shape = " ".join(f"{x:.7f},{y:.7f}" for x, y in coords)
            rshape = " ".join(f"{x:.7f},{y:.7f}" for x, y in reversed(coords))
            attrs = f'type="{b.edge_type}" numLanes="{lanes}" name={quoteattr(b.name)}'
            if b.forward:
                edge_lines.append(
                    f'    <edge id="{eid}" from="{frm}" to="{to}" {attrs} shape="{shape}">{params}</edge>'
                )
            if b.backward:
                edge_lines.append(
                    f'    <edge id="-{eid}" from="{to}" to="{frm}" {attrs} shape="{rshape}">{params}</edge>'
                )
            fixes["one_way_blocks" if oneway else "two_way_blocks"] += 1
    nod = tmp / "dc.nod.xml"
    edg = tmp / "dc.edg.xml"
    typ = tmp / "dc.typ.xml"
    nod.write_text("<nodes>\n" + "\n".join(node_lines + extra_nodes) + "\n</nodes>\n")
    edg.write_text("<edges>\n" + "\n".join(edge_lines) + "\n</edges>\n")
    typ_lines = [
        f'    <type id="{tid}" numLanes="{t["lanes"]}" speed="{t["speed_mph"] * MPH:.2f}"'
        f' priority="{t["priority"]}" disallow="pedestrian"/>'
        for tid, t in types.items()
    ]
    typ.write_text("<types>\n" + "\n".join(typ_lines) + "\n</types>\n")
    return nod, edg, typ, dict(fixes)


def _params(b: Block) -> str:
    items = [("dc.street_id", str(b.street_id))]
    if b.class_from_street:
        items.append(("dc.class_from", "street name"))
    if b.major is not None:
        items += [
            ("dc.roadwaysegid", str(b.major["roadwaysegid"])),
            ("dc.directionality", b.major["directionality"]),
            ("dc.functional_class", b.major["functional_class"]),
        ]
    inner = "".join(f"<param key={quoteattr(k)} value={quoteattr(v)}/>" for k, v in items)
    return inner


def _types(recipe: dict[str, Any]) -> dict[str, dict[str, Any]]:
    types = {k: dict(v) for k, v in DEFAULT_TYPES.items()}
    for tid, over in (recipe.get("types") or {}).items():
        if tid not in types:
            msg = f"recipe {recipe.get('name')}: unknown type {tid!r}; known: {sorted(types)}"
            raise DcGisError(msg)
        types[tid].update(over)
    return types


# --- counts ------------------------------------------------------------------------


def aadt_edge_counts(
    net_file: Path, aadt_path: Path
) -> tuple[list[demand.EdgeCount], dict[str, Any]]:
    """Daily counts per SUMO edge from the AADT segments lying along it.

    DDOT's AADT is the two-way total: split equally between the two
    directions of a two-way street, all of it on a one-way edge.
    """
    import sumolib
    from shapely import STRtree
    from shapely.geometry import LineString

    net = sumolib.net.readNet(str(net_file), withInternal=False)
    edges = [e for e in net.getEdges() if e.allows("passenger")]
    lines = [LineString(e.getShape()) for e in edges]
    aadt = _read_lines(aadt_path, what="AADT segments")
    tree = STRtree(lines)
    best: dict[int, tuple[float, int]] = {}
    segs = []
    for k, row in enumerate(aadt.itertuples(index=False)):
        xy = LineString([net.convertLonLat2XY(x, y) for x, y in row.geometry.coords])
        segs.append((int(row.OBJECTID), float(row.AADT)))
        zone = xy.buffer(MATCH_BUFFER_M, cap_style="flat")
        for i in tree.query(zone):
            line = lines[int(i)]
            overlap = line.intersection(zone).length
            if (
                overlap >= MATCH_SHARE * min(line.length, xy.length)
                and overlap > best.get(int(i), (0.0, -1))[0]
            ):
                best[int(i)] = (overlap, k)
    pairs = {(e.getFromNode().getID(), e.getToNode().getID()) for e in edges}
    counts = []
    for i in sorted(best, key=lambda i: edges[i].getID()):
        e = edges[i]
        oid, value = segs[best[i][1]]
        two_way = (e.getToNode().getID(), e.getFromNode().getID()) in pairs
        counts.append(
            demand.EdgeCount(
                e.getID(), value / 2 if two_way else value, f"AADT 2024 OBJECTID {oid}"
            )
        )
    info = {
        "aadt_segments": len(aadt),
        "aadt_segments_matched": len({best[i][1] for i in best}),
        "counted_edges": len(counts),
    }
    return counts, info


# --- build ---------------------------------------------------------------------------


def build(recipe: dict[str, Any], *, out_dir: Path, data_dir: Path | None, seed: int) -> Path:
    """Build a DC scenario from street blocks + major roads (+ AADT); return scenario.yaml."""
    import geopandas as gpd  # noqa: F401  (fail early if the geo stack is missing)

    name = str(recipe["name"])
    blocks_path = _require(data_dir, recipe.get("source", {}).get("blocks", BLOCKS_FILE), name)
    major_path = _require(data_dir, recipe.get("source", {}).get("major_roads", MAJOR_FILE), name)
    bbox_cfg = recipe.get("bbox")
    if bbox_cfg == "aadt":
        bbox: osm.Bbox | None = aadt_bbox(data_dir, name)
    else:
        bbox = osm.parse_bbox(bbox_cfg)
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    blocks, fixes = load_blocks(blocks_path, bbox=bbox)
    major = _read_lines(major_path, what="major roads")
    matches = match_major_roads(blocks, major)
    edges = blocks_to_edges(blocks, matches)
    share = recipe.get("street_class_share")
    if share is not None:
        fixes["class_from_street_blocks"] = inherit_street_class(edges, min_share=float(share))
    types = _types(recipe)
    net_file = out / f"{name}.net.xml"
    with tempfile.TemporaryDirectory(prefix="patrol-dc-") as tmp:
        nod, edg, typ, more = write_plain_xml(blocks, edges, Path(tmp), types)
        fixes.update(more)
        run_tool(
            [
                binary("netconvert"),
                "--node-files", str(nod),
                "--edge-files", str(edg),
                "--type-files", str(typ),
                *NETCONVERT_DC_OPTIONS,
                *[str(v) for v in recipe.get("netconvert_extra", ())],
                "--output-file", str(net_file),
                "--no-warnings",
            ],
            what=f"netconvert (DC blocks for {name})",
        )  # fmt: skip
    scc = prune.prune_to_largest_scc(
        net_file,
        vclass=PATROL_VCLASS,
        min_share=float(recipe.get("min_scc_share", prune.MIN_SCC_SHARE)),
        what=f"scenario {name}",
    )
    fixes["major_matched_blocks"] = sum(m is not None for m in matches)
    counts = None
    count_info: dict[str, Any] = {}
    traffic = recipe.get("traffic") or {}
    if traffic.get("mode") == "counts":
        counts, count_info = aadt_edge_counts(net_file, _require(data_dir, AADT_FILE, name))
    rel = [
        (BLOCKS_FILE, "DC street centerlines by block (DDOT via DC Open Data): geometry, names"),
        (MAJOR_FILE, "DDOT major roads 2016: one-way direction and functional class"),
    ]
    if counts:
        rel.append((AADT_FILE, "DDOT 2024 AADT traffic counts per segment: the demand targets"))
    lic = (
        "Government of the District of Columbia, DC Open Data (opendata.dc.gov / DC GIS); "
        "generally CC BY 4.0 (check the portal entry before redistribution) — credit the "
        "District of Columbia"
    )
    sources = [{"file": f, "what": w, "licence": lic} for f, w in rel]
    box_txt = ",".join(f"{v:.6f}" for v in bbox) if bbox else "citywide"
    return assemble_scenario(
        out,
        name=name,
        net_file=net_file,
        recipe=recipe,
        seed=seed,
        scc=scc,
        fuel_points=[],
        extra_additional=[],
        sources=sources,
        build_notes=[
            f"Blocks with their midpoint in {box_txt}: {fixes.get('blocks_in', 0)}; "
            f"{fixes['major_matched_blocks']} lie along a DDOT major road "
            f"(>= {MATCH_SHARE:.0%} within {MATCH_BUFFER_M:.0f} m).",
            "Fixed before netconvert: "
            + ", ".join(
                f"{k} {v}" for k, v in sorted(fixes.items()) if k.endswith(("removed", "split"))
            ),
            "Types (lanes two-way/one-way, mph): "
            + "; ".join(
                f"{k} {t['lanes']}/{t['lanes_oneway']}, {t['speed_mph']}" for k, t in types.items()
            ),
            "netconvert "
            + " ".join([*NETCONVERT_DC_OPTIONS, *map(str, recipe.get("netconvert_extra", ()))]),
        ],
        build_command=f"patrol nets build --scenario {name}",
        counts=counts,
        net_report_extra={
            "source_fixes": {
                k: int(fixes.get(k, 0))
                for k in (
                    "blocks_in",
                    "zero_length_removed",
                    "duplicates_removed",
                    "loops_split",
                    "one_way_blocks",
                    "two_way_blocks",
                    "major_matched_blocks",
                    "class_from_street_blocks",
                )
            },
            **({"aadt": count_info} if count_info else {}),
        },
    )
