"""Crime-data ingest: raw DC MPD / Seattle SPD / synthetic files -> ``incidents.parquet``.

Why pyarrow: it is already the project's Parquet engine, its CSV reader
parses multi-threaded straight into columns (gzip inflated by ISA-L), and its
compute kernels parse timestamps column-wise; pandas is used only for what it
does best here (time-zone rules, group-bys). No row is dropped silently: every
rejected row goes to the quarantine with a reason. How it stays near the speed
of a bare CSV read: docs/incidents.md.

Python API::

    from forecasting.incidents.ingest import ingest, write_outputs
    result = ingest("dc", ["Crime_Incidents_in_2024.csv"], data_dir=None)
    write_outputs(result, "runs/data/dc/incidents.parquet")

See ``docs/incidents.md`` for the output schema and the rules.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from forecasting.incidents.admin_join import PolygonLayer, read_polygons, utm_crs
from forecasting.incidents.ingest import dc as dc_src
from forecasting.incidents.ingest import seattle as sea_src
from forecasting.incidents.ingest._errors import (
    IngestError,
    MalformedFileError,
    SchemaMismatchError,
    StrictQuarantineError,
)
from forecasting.incidents.ingest._parse import DEFAULT_MAX_REPORT_LAG_DAYS
from forecasting.incidents.ingest._pipeline import (
    AREA_TOLERANCE_M,
    CITIES,
    IngestResult,
    ingest_frames,
)
from forecasting.incidents.ingest._quarantine import REASONS
from patrol_io.data_dir import resolve_data_dir

__all__ = [
    "ADMIN_COLUMNS",
    "CITIES",
    "CITY_TIMEZONES",
    "REASONS",
    "IngestError",
    "IngestResult",
    "MalformedFileError",
    "SchemaMismatchError",
    "StrictQuarantineError",
    "expand_inputs",
    "ingest",
    "output_paths",
    "write_outputs",
]

CITY_TIMEZONES = {"dc": dc_src.TIMEZONE, "seattle": sea_src.TIMEZONE}
DC_CRS = "EPSG:26985"
SEATTLE_CRS = "EPSG:32610"

# Boundary files under the data directory (its layout: docs/data.md).
DC_BOUNDARIES = {
    "area": ("dc/boundaries/dc_boundary.geojson", None),
    "ward_2012": ("dc/boundaries/dc_wards_2012.geojson", "WARD"),
    "ward_2022": ("dc/boundaries/dc_wards_2022.geojson", "WARD"),
    "psa": ("dc/boundaries/dc_police_service_areas.geojson", "PSA"),
    "district": ("dc/boundaries/dc_police_districts.geojson", "DISTRICT"),
    "neighborhood_cluster": ("dc/boundaries/dc_neighborhood_clusters.geojson", "NAME"),
    "block_group": ("dc/boundaries/dc_census_block_groups_2010.geojson", "GEOID"),
}
SEATTLE_BOUNDARIES = {
    "beat": ("seattle/boundaries/seattle_police_beats_2018-present.geojson", "beat"),
    "mcpp": ("seattle/boundaries/seattle_mcpp_boundaries.geojson", "NEIGHBORHOOD"),
}

# The columns after CORE_FIELDS, per city (all strings): joined units, then the row's own.
_DC_ADMIN = ["ward", "ward_version", "psa", "district", "neighborhood_cluster", "block_group"]
ADMIN_COLUMNS: dict[str, list[str]] = {
    "dc": _DC_ADMIN + [f"src_{k}" for k in dc_src.SOURCE_ADMIN],
    "synthetic": _DC_ADMIN + [f"src_{k}" for k in dc_src.SOURCE_ADMIN],
    "seattle": ["beat", "mcpp", "precinct"] + [f"src_{k}" for k in sea_src.SOURCE_ADMIN],
}


def expand_inputs(
    inputs: Iterable[str | Path], *, city: str | None = None
) -> tuple[list[Path], list[dict[str, str]]]:
    """Files as given, and the files of given directories (*.csv, *.tsv, optionally .gz).

    A file named explicitly is always read (and fails loudly if it is not the
    city's schema); of a directory's files, those whose header is not the city's
    schema (a provenance table, a README export) are skipped and listed.
    """
    from forecasting.incidents.ingest import dc as dc_src
    from forecasting.incidents.ingest import seattle as sea_src
    from forecasting.incidents.ingest._read import _head_bytes, _header

    schema = sea_src.SCHEMA if city == "seattle" else dc_src.SCHEMA
    out: list[Path] = []
    skipped: list[dict[str, str]] = []
    for item in inputs:
        p = Path(item)
        if not p.is_dir():
            out.append(p)
            continue
        found = sorted(
            q
            for q in p.iterdir()
            if q.is_file() and q.name.endswith((".csv", ".tsv", ".csv.gz", ".tsv.gz"))
        )
        for q in found:
            try:
                names, _, _ = _header(q, _head_bytes(q)[0])
                schema.resolve(q, names)
            except (IngestError, OSError) as exc:
                skipped.append({"path": str(q), "why": str(exc)[:300]})
                continue
            out.append(q)
        if not found:
            msg = f"{p}: directory has no .csv/.tsv(.gz) files to ingest"
            raise IngestError(msg)
    if not out:
        msg = "no input files to ingest: pass raw crime files or directories with --input" + (
            f" (skipped: {[s['path'] for s in skipped]})" if skipped else ""
        )
        raise IngestError(msg)
    return out, skipped


@lru_cache(maxsize=32)
def _layer(
    path: str,
    label: str,
    crs: str,
    exclude: tuple[str, ...],
    keep: tuple[str, ...],
    snap_m: float = 50.0,
) -> PolygonLayer:
    return PolygonLayer.from_file(
        path, label, crs=crs, exclude=exclude, keep=keep, name=label.lower(), snap_m=snap_m
    )


@lru_cache(maxsize=8)
def _area(path: str, crs: str) -> PolygonLayer:
    """The file's polygons dissolved into one outline, for the out-of-area check."""
    return PolygonLayer.from_file(
        path,
        None,
        crs=crs,
        name=f"the area of {Path(path).name}",
        dissolve="inside",
        tie_m=0.0,
        snap_m=AREA_TOLERANCE_M,
    )


def _need(root: Path | None, rel: str, city: str) -> str:
    if root is None:
        msg = (
            f"--city {city} needs the boundary files under the data directory ({rel}): pass "
            "--data-dir, set PATROL_DATA_DIR, or use --city synthetic"
        )
        raise FileNotFoundError(msg)
    path = root / rel
    if not path.is_file():
        msg = f"{path}: boundary file not found (needed for --city {city}); check --data-dir"
        raise FileNotFoundError(msg)
    return str(path)


def ingest(
    city: str,
    inputs: Iterable[str | Path],
    *,
    data_dir: str | Path | None = None,
    boundary: str | Path | None = None,
    strict: bool = False,
    max_report_lag_days: float = DEFAULT_MAX_REPORT_LAG_DAYS,
) -> IngestResult:
    """Ingest raw files of one city; see ``docs/incidents.md``.

    ``boundary``: a polygon file for the out-of-area check (default: the city's
    own boundary from the data directory; for ``synthetic`` none unless given).
    ``strict``: raise ``StrictQuarantineError`` (carrying ``.result``) when any
    row is quarantined.
    """
    files, skipped = expand_inputs(inputs, city=city)
    layers: dict[str, PolygonLayer] = {}
    area: PolygonLayer | str | None = None
    if city == "dc":
        root = resolve_data_dir(data_dir)
        crs = DC_CRS
        for name, (rel, label) in DC_BOUNDARIES.items():
            path = _need(root, rel, city)
            if name == "area":
                area = _area(str(boundary or path), crs)
            else:
                layers[name] = _layer(path, label, crs, (), ())
    elif city == "seattle":
        root = resolve_data_dir(data_dir)
        crs = SEATTLE_CRS
        beats = _need(root, SEATTLE_BOUNDARIES["beat"][0], city)
        # The city is the union of its beats (beat 99 is water / outside): the beat join
        # doubles as the out-of-area check, points more than AREA_TOLERANCE_M away being out.
        layers["beat"] = _layer(
            beats, "beat", crs, (sea_src.OUTSIDE_BEAT,), ("first_precinct",), AREA_TOLERANCE_M
        )
        mcpp = _need(root, SEATTLE_BOUNDARIES["mcpp"][0], city)
        layers["mcpp"] = _layer(mcpp, "NEIGHBORHOOD", crs, (), ("PRECINCT",))
        area = _area(str(boundary), crs) if boundary else "beat"
    elif city == "synthetic":
        crs = "EPSG:32618"
        if boundary:
            gdf = read_polygons(Path(boundary))
            c = gdf.geometry.to_crs(4326).union_all().centroid
            crs = utm_crs(c.x, c.y)
            area = _area(str(boundary), crs)
    else:
        msg = f"unknown city {city!r}: choose one of {', '.join(CITIES)}"
        raise IngestError(msg)
    result = ingest_frames(
        city, files, layers=layers, area=area, crs=crs, max_report_lag_days=max_report_lag_days
    )
    result.summary["skipped_files"] = skipped
    if strict and result.quarantine.num_rows:
        q = result.summary["quarantined_by_reason"]
        msg = (
            f"--strict: {result.quarantine.num_rows} of {result.summary['rows_read']} rows were "
            f"quarantined ({', '.join(f'{k}: {v}' for k, v in q.items())}); inspect the "
            "quarantine file, fix the inputs or drop --strict"
        )
        err = StrictQuarantineError(msg)
        err.result = result  # type: ignore[attr-defined]
        raise err
    return result


def output_paths(out_path: str | Path) -> dict[str, Path]:
    """incidents.parquet -> its quarantine and summary files beside it."""
    out = Path(out_path)
    stem = out.name[: -len(".parquet")] if out.name.endswith(".parquet") else out.name
    return {
        "incidents": out,
        "quarantine": out.with_name(f"{stem}.quarantine.parquet"),
        "summary": out.with_name(f"{stem}.summary.json"),
    }


def write_outputs(
    result: IngestResult, out_path: str | Path, *, incidents: bool = True
) -> dict[str, Path]:
    """Write incidents.parquet, <stem>.quarantine.parquet and <stem>.summary.json."""
    paths = output_paths(out_path)
    paths["incidents"].parent.mkdir(parents=True, exist_ok=True)
    if incidents:
        meta = {b"patrol.schema_version": b"1", b"patrol.city": result.summary["city"].encode()}
        table = result.incidents.replace_schema_metadata(meta)
        # Min/max statistics for the numbers and times (a reader filtering by date uses
        # them); those of the text columns cost a sixth of the writing and prune nothing.
        stats = [f.name for f in table.schema if not pa.types.is_string(f.type)]
        pq.write_table(table, paths["incidents"], compression="zstd", write_statistics=stats)
    pq.write_table(result.quarantine, paths["quarantine"], compression="zstd")
    paths["summary"].write_text(json.dumps(result.summary, indent=2))
    return paths
