"""Scenarios from OpenStreetMap, for any city (recipe ``kind: osm`` and ``patrol nets build-osm``).

The recipe (:data:`NETCONVERT_OSM_OPTIONS`, see docs/networks.md):
passenger and authority roads only, junction clusters joined (dual
carriageways, circles), OSM signals kept and more guessed, ramps and
roundabouts guessed, geometry-only nodes removed, isolated edges removed;
then the largest strongly connected part is kept (:mod:`sumo_nets.prune`),
so the patrol can't be trapped. ``polyconvert`` adds buildings/POIs when the
extract has them; ``amenity=fuel`` becomes the patrol's fuel stations.

The parts every real-city scenario has (stations, start edges, zone
polygons, demand, README, report) are assembled by :mod:`sumo_nets.assemble`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from patrol_io.sumo_home import binary, run_tool, sumo_home
from patrol_io.vehicle import PATROL_VCLASS
from sumo_nets import prune
from sumo_nets.assemble import assemble_scenario
from sumo_nets.city_settings import city_settings

Bbox = tuple[float, float, float, float]  # west, south, east, north (lon/lat, WGS84)

# The documented netconvert recipe for OSM input (docs/networks.md explains each).
NETCONVERT_OSM_OPTIONS: tuple[str, ...] = (
    "--keep-edges.by-vclass", f"passenger,{PATROL_VCLASS}",
    "--remove-edges.isolated",
    "--junctions.join",
    "--tls.guess-signals",
    "--tls.discard-simple",
    "--tls.join",
    "--tls.guess",
    "--ramps.guess",
    "--roundabouts.guess",
    "--geometry.remove",
    "--output.street-names",
    "--output.original-names",
)  # fmt: skip


class OsmInputError(ValueError):
    """The OSM input can't be used: unreadable, not OSM, or no roads in the bbox."""


# --- reading and checking the OSM input --------------------------------------


@dataclass
class OsmSummary:
    """What the extract holds, from one pass of pyosmium (before netconvert)."""

    path: str
    nodes: int = 0
    ways: int = 0
    road_ways: int = 0  # highway=* ways a car may use
    road_ways_in_bbox: int = 0
    buildings: int = 0
    fuel: list[tuple[float, float, str]] = field(default_factory=list)  # lon, lat, name
    data_bbox: Bbox | None = None


# highway values netconvert's OSM typemap turns into car roads.
CAR_HIGHWAYS = frozenset(
    [
        "motorway",
        "motorway_link",
        "trunk",
        "trunk_link",
        "primary",
        "primary_link",
        "secondary",
        "secondary_link",
        "tertiary",
        "tertiary_link",
        "unclassified",
        "residential",
        "living_street",
        "service",
        "road",
    ]
)


def parse_bbox(text: str | Sequence[float] | None) -> Bbox | None:
    """``"W,S,E,N"`` (lon/lat) or a 4-sequence -> checked tuple; None stays None."""
    if text is None:
        return None
    try:
        parts = [float(v) for v in (text.split(",") if isinstance(text, str) else text)]
    except ValueError as exc:
        msg = f"bbox {text!r}: expected four numbers W,S,E,N in degrees (lon/lat)"
        raise OsmInputError(msg) from exc
    if len(parts) != 4:
        msg = f"bbox {text!r}: expected four numbers W,S,E,N, got {len(parts)}"
        raise OsmInputError(msg)
    w, s, e, n = parts
    problems = []
    if not (-180 <= w < e <= 180):
        problems.append(f"west {w} must be < east {e}, both in [-180, 180]")
    if not (-90 <= s < n <= 90):
        problems.append(f"south {s} must be < north {n}, both in [-90, 90]")
    if problems:
        msg = f"bbox {text!r}: " + "; ".join(problems) + " (order is W,S,E,N, lon/lat)"
        raise OsmInputError(msg)
    return (w, s, e, n)


def _inside(lon: float, lat: float, bbox: Bbox) -> bool:
    return bbox[0] <= lon <= bbox[2] and bbox[1] <= lat <= bbox[3]


def read_osm(osm_path: str | Path, *, bbox: Bbox | None, xml_out: Path) -> OsmSummary:
    """Check ``osm_path`` (.osm, .osm.gz, .osm.bz2, .pbf) and write it as OSM XML for netconvert.

    netconvert reads only OSM XML; pyosmium converts PBF. Raises
    :class:`OsmInputError` for an unreadable or non-OSM file and for a bbox
    with no roads.
    """
    import osmium

    path = Path(osm_path)
    if not path.is_file():
        msg = f"OSM file {path} does not exist: give an .osm, .osm.gz or .osm.pbf extract"
        raise OsmInputError(msg)
    summary = OsmSummary(path=str(path))
    lons: list[float] = []
    lats: list[float] = []
    xml_out.parent.mkdir(parents=True, exist_ok=True)
    if xml_out.exists():
        xml_out.unlink()
    try:
        writer = osmium.SimpleWriter(str(xml_out))
        try:
            fp = osmium.FileProcessor(str(path)).with_locations()
            for entity in fp:
                obj: Any = entity  # Node | Way | Relation | … (pyosmium's union)
                if obj.is_node():
                    summary.nodes += 1
                    if obj.location.valid():
                        lons.append(obj.location.lon)
                        lats.append(obj.location.lat)
                        if obj.tags.get("amenity") == "fuel":
                            summary.fuel.append(
                                (obj.location.lon, obj.location.lat, obj.tags.get("name", ""))
                            )
                elif obj.is_way():
                    summary.ways += 1
                    _count_way(obj, summary, bbox)
                writer.add(obj)
        finally:
            writer.close()
    except RuntimeError as exc:
        msg = (
            f"{path} is not a readable OpenStreetMap file ({exc}); give OSM XML (.osm, "
            ".osm.gz, .osm.bz2) or PBF (.osm.pbf), e.g. from `patrol nets download`"
        )
        raise OsmInputError(msg) from exc
    if lons:
        summary.data_bbox = (min(lons), min(lats), max(lons), max(lats))
    if summary.nodes == 0 or summary.road_ways == 0:
        msg = (
            f"{path}: no roads found ({summary.nodes} nodes, {summary.ways} ways, none tagged "
            "highway=* for cars); is it an OSM extract of a road network?"
        )
        raise OsmInputError(msg)
    if bbox is not None and summary.road_ways_in_bbox == 0:
        data = summary.data_bbox
        where = f"; the data covers {','.join(f'{v:.5f}' for v in data)}" if data else ""
        msg = (
            f"{path}: no roads inside bbox {','.join(f'{v:.5f}' for v in bbox)} (W,S,E,N)"
            f"{where}. Check the bbox order (W,S,E,N, lon/lat) and that it overlaps the extract"
        )
        raise OsmInputError(msg)
    return summary


def _count_way(way: Any, summary: OsmSummary, bbox: Bbox | None) -> None:
    tags = way.tags
    if "building" in tags:
        summary.buildings += 1
    locs = [n.location for n in way.nodes if n.location.valid()]
    if tags.get("amenity") == "fuel" and locs:
        lon = sum(loc.lon for loc in locs) / len(locs)
        lat = sum(loc.lat for loc in locs) / len(locs)
        summary.fuel.append((lon, lat, tags.get("name", "")))
    if tags.get("highway") in CAR_HIGHWAYS:
        summary.road_ways += 1
        if bbox is None or any(_inside(loc.lon, loc.lat, bbox) for loc in locs):
            summary.road_ways_in_bbox += 1


def netconvert_osm(
    osm_xml: Path, net_out: Path, *, bbox: Bbox | None, extra: Sequence[str] = ()
) -> None:
    args = [binary("netconvert"), "--osm-files", str(osm_xml), *NETCONVERT_OSM_OPTIONS]
    if bbox is not None:
        args += ["--keep-edges.in-geo-boundary", ",".join(f"{v:.7f}" for v in bbox)]
    args += [*extra, "--output-file", str(net_out), "--no-warnings"]
    run_tool(args, what=f"netconvert (OSM {osm_xml.name})")


def polyconvert_osm(osm_xml: Path, net_file: Path, poly_out: Path) -> None:
    """Buildings and POIs for display, with SUMO's own OSM polygon typemap."""
    typemap = sumo_home() / "data" / "typemap" / "osmPolyconvert.typ.xml"
    run_tool(
        [
            binary("polyconvert"),
            "--net-file", str(net_file),
            "--osm-files", str(osm_xml),
            "--type-file", str(typemap),
            "--output-file", str(poly_out),
            "--no-warnings",
        ],
        what=f"polyconvert (OSM {osm_xml.name})",
    )  # fmt: skip


# --- building a scenario -------------------------------------------------------


def build(recipe: dict[str, Any], *, out_dir: Path, data_dir: Path | None, seed: int) -> Path:
    """Build a scenario from an OSM recipe (``sumo_nets/<name>/recipe.yaml``); return scenario.yaml."""
    source = recipe.get("source") or {}
    rel = source.get("osm")
    if not rel:
        msg = f"recipe {recipe.get('name')}: source.osm (path under the data dir) is missing"
        raise OsmInputError(msg)
    osm_path = Path(rel)
    if not osm_path.is_absolute():
        if data_dir is None:
            msg = (
                f"recipe {recipe.get('name')} needs the shared data file {rel}: pass "
                "--data-dir or set PATROL_DATA_DIR"
            )
            raise FileNotFoundError(msg)
        osm_path = Path(data_dir) / rel
    return build_from_file(
        osm_path,
        name=recipe["name"],
        bbox=recipe.get("bbox"),
        out_dir=out_dir,
        data_dir=data_dir,
        seed=seed,
        recipe={"build_command": f"patrol nets build --scenario {recipe['name']}", **recipe},
    )


def build_from_file(
    osm_path: str | Path,
    *,
    name: str,
    bbox: str | Sequence[float] | None,
    out_dir: Path,
    data_dir: Path | None = None,
    seed: int = 0,
    recipe: dict[str, Any] | None = None,
    city: str | None = None,
    tz: str | None = None,
    dates: str | None = None,
) -> Path:
    """Ad-hoc build of any OSM extract into ``out_dir``; return the scenario.yaml path.

    ``recipe`` gives the optional settings of a shipped recipe (city,
    timezone, date window, traffic, stations); an ad-hoc build uses the
    defaults documented in docs/networks.md, and takes its time zone and dates
    from ``tz``/``dates``, the ``city`` preset or the extract's location
    (:func:`sumo_nets.city_settings.city_settings`), checked before netconvert runs.
    """
    recipe = dict(recipe or {})
    box = parse_bbox(bbox)
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    net_file = out / f"{name}.net.xml"
    clock_note: list[str] = []
    with tempfile.TemporaryDirectory(prefix="patrol-osm-") as tmp:
        osm_xml = Path(tmp) / "source.osm"
        summary = read_osm(osm_path, bbox=box, xml_out=osm_xml)
        if "timezone" not in recipe:
            area = box or summary.data_bbox
            centre = None if area is None else ((area[0] + area[2]) / 2, (area[1] + area[3]) / 2)
            settings = city_settings(name=name, centre=centre, city=city, tz=tz, dates=dates)
            recipe.update(settings.recipe_keys())
            clock_note.append(settings.describe() + ".")
        netconvert_osm(osm_xml, net_file, bbox=box, extra=recipe.get("netconvert_extra", ()))
        scc = prune.prune_to_largest_scc(
            net_file,
            vclass=PATROL_VCLASS,
            min_share=float(recipe.get("min_scc_share", prune.MIN_SCC_SHARE)),
            what=f"scenario {name}",
        )
        extra_add: list[str] = []
        if summary.buildings:
            poly = out / "buildings.poly.xml"
            polyconvert_osm(osm_xml, net_file, poly)
            extra_add.append(poly.name)
    rel_source = _relative_source(Path(osm_path), data_dir)
    sources = [
        {
            "file": rel_source,
            "what": "OpenStreetMap extract",
            "licence": "© OpenStreetMap contributors, ODbL 1.0 (opendatacommons.org/licenses/odbl)",
        }
    ]
    flags = [("--bbox", ",".join(str(v) for v in box) if box else None), ("--city", city),
             ("--tz", tz), ("--dates", dates)]  # fmt: skip
    build_cmd = recipe.get(
        "build_command",
        f"patrol nets build-osm --osm {rel_source} --name {name}"
        + "".join(f" {flag}={value}" for flag, value in flags if value),
    )
    return assemble_scenario(
        out,
        name=name,
        net_file=net_file,
        recipe=recipe,
        seed=seed,
        scc=scc,
        fuel_points=summary.fuel,
        extra_additional=extra_add,
        sources=sources,
        build_notes=[
            f"OSM read with pyosmium: {summary.nodes} nodes, {summary.ways} ways, "
            f"{summary.road_ways} car roads, {summary.buildings} buildings, "
            f"{len(summary.fuel)} amenity=fuel.",
            "netconvert "
            + " ".join(NETCONVERT_OSM_OPTIONS)
            + (f" --keep-edges.in-geo-boundary {','.join(str(v) for v in box)}" if box else ""),
            *clock_note,
        ],
        build_command=build_cmd,
    )


def _relative_source(path: Path, data_dir: Path | None) -> str:
    if data_dir is not None:
        try:
            return str(path.resolve().relative_to(Path(data_dir).resolve()))
        except ValueError:
            pass
    return path.name
