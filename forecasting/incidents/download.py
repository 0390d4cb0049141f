"""Fetch the raw crime files from the public portals (for users with internet).

- DC: the MPD ArcGIS map service behind DC Open Data ("Crime Incidents in
  YYYY"). Each year is one layer, and the layer ids are not in year order, so
  the layer is found by its name ("Crime Incidents - 2024") in the service's
  layer list; records are paged with ``resultOffset``/``resultRecordCount``
  until the service stops reporting ``exceededTransferLimit``. The CSV written
  has the layer's fields in the layer's order, dates as the portal's CSV writes
  them (``2024/09/30 04:00:00+00``, UTC).
- Seattle: the Socrata API of data.seattle.gov (dataset ``tazs-3rd5``), paged
  with ``$limit``/``$offset`` in a stable ``$order`` until a short page; the CSV
  written uses the portal's column headers (``Offense Start DateTime`` …) and
  the API's ISO local times.

Both write exactly what ``patrol data ingest`` reads. ``base_url`` points the
client at a mirror or a test server. Files are written atomically (``.part``
then renamed), so an interrupted download leaves no half file behind.
"""

from __future__ import annotations

import csv
import json
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

DC_BASE_URL = "https://maps2.dcgis.dc.gov/dcgis/rest/services"
DC_SERVICE = "FEEDS/MPD/MapServer"
DC_PAGE_SIZE = 1000  # the service's maxRecordCount is at least this
SEATTLE_BASE_URL = "https://data.seattle.gov"
SEATTLE_DATASET = "tazs-3rd5"
SEATTLE_PAGE_SIZE = 50_000

# Socrata API field -> the portal CSV header (the order of the portal's export).
SEATTLE_API_TO_PORTAL = {
    "report_number": "Report Number",
    "offense_id": "Offense ID",
    "offense_start_datetime": "Offense Start DateTime",
    "offense_end_datetime": "Offense End DateTime",
    "report_datetime": "Report DateTime",
    "group_a_b": "Group A B",
    "crime_against_category": "Crime Against Category",
    "offense_parent_group": "Offense Parent Group",
    "offense": "Offense",
    "offense_code": "Offense Code",
    "precinct": "Precinct",
    "sector": "Sector",
    "beat": "Beat",
    "mcpp": "MCPP",
    "_100_block_address": "100 Block Address",
    "longitude": "Longitude",
    "latitude": "Latitude",
}


class DownloadError(ValueError):
    """A portal request failed or answered something unexpected."""


def _get_json(url: str, *, timeout: float, tries: int = 3) -> Any:
    last: Exception | None = None
    for attempt in range(tries):
        try:
            req = urllib.request.Request(url, headers={"User-Agent": "patrol-testbed/0.1"})
            with urllib.request.urlopen(req, timeout=timeout) as resp:
                return json.loads(resp.read().decode("utf-8"))
        except urllib.error.HTTPError as exc:
            if exc.code < 500:
                msg = f"{url}: HTTP {exc.code} {exc.reason}; check --base-url and --year"
                raise DownloadError(msg) from exc
            last = exc
        except (urllib.error.URLError, TimeoutError, json.JSONDecodeError) as exc:
            last = exc
        time.sleep(0.5 * 2**attempt)
    msg = f"{url}: request failed after {tries} tries ({last}); check the network or --base-url"
    raise DownloadError(msg)


def _write_csv(path: Path, header: list[str], rows: Iterator[list[str]]) -> int:
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    n = 0
    with open(part, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow(row)
            n += 1
    part.replace(path)
    return n


# DC ---------------------------------------------------------------------------------


def _dc_layer_id(base: str, year: int, *, timeout: float) -> int:
    info = _get_json(f"{base}/{DC_SERVICE}?f=json", timeout=timeout)
    layers = info.get("layers", []) if isinstance(info, dict) else []
    wanted = f"crime incidents - {year}"
    for layer in layers:
        if str(layer.get("name", "")).strip().lower() == wanted:
            return int(layer["id"])
    names = sorted(str(x.get("name")) for x in layers if "crime" in str(x.get("name", "")).lower())
    msg = f"{base}/{DC_SERVICE}: no layer named 'Crime Incidents - {year}' (crime layers: {names})"
    raise DownloadError(msg)


def _dc_value(value: Any, is_date: bool) -> str:
    if value is None:
        return ""
    if is_date:
        t = datetime.fromtimestamp(int(value) / 1000, tz=UTC)
        return t.strftime("%Y/%m/%d %H:%M:%S+00")
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return repr(value)
    return str(value)


def download_dc(
    year: int,
    out_dir: Path,
    *,
    base_url: str | None = None,
    page_size: int | None = None,
    timeout: float = 60.0,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """One year of DC MPD crime incidents -> ``out_dir/dc_crime_incidents_<year>.csv``."""
    base = (base_url or DC_BASE_URL).rstrip("/")
    size = page_size or DC_PAGE_SIZE
    layer = _dc_layer_id(base, year, timeout=timeout)
    fields: list[str] = []
    dates: set[str] = set()
    pages: list[list[list[str]]] = []
    offset = 0
    while True:
        q = urllib.parse.urlencode(
            {
                "where": "1=1",
                "outFields": "*",
                "returnGeometry": "false",
                "orderByFields": "OBJECTID",
                "resultOffset": offset,
                "resultRecordCount": size,
                "f": "json",
            }
        )
        page = _get_json(f"{base}/{DC_SERVICE}/{layer}/query?{q}", timeout=timeout)
        if not isinstance(page, dict) or "error" in page or "features" not in page:
            msg = f"{base}/{DC_SERVICE}/{layer}/query: unexpected answer {str(page)[:200]}"
            raise DownloadError(msg)
        if not fields:
            fields = [f["name"] for f in page.get("fields", [])]
            dates = {
                f["name"] for f in page.get("fields", []) if f.get("type") == "esriFieldTypeDate"
            }
        feats = page["features"]
        if not fields and feats:
            fields = list(feats[0].get("attributes", {}))
        pages.append(
            [[_dc_value(f.get("attributes", {}).get(k), k in dates) for k in fields] for f in feats]
        )
        offset += len(feats)
        if progress:
            progress(f"dc {year}: {offset} records")
        if not feats or not page.get("exceededTransferLimit", False):
            break
    out = Path(out_dir) / f"dc_crime_incidents_{year}.csv"
    _write_csv(out, fields, (row for p in pages for row in p))
    return out


# Seattle ------------------------------------------------------------------------------


def download_seattle(
    out_dir: Path,
    *,
    year: int | None = None,
    base_url: str | None = None,
    page_size: int | None = None,
    timeout: float = 60.0,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """SPD Crime Data (all years, or offenses starting in ``year``) -> a CSV in ``out_dir``."""
    base = (base_url or SEATTLE_BASE_URL).rstrip("/")
    size = page_size or SEATTLE_PAGE_SIZE
    rows: list[dict[str, Any]] = []
    offset = 0
    where = None
    if year is not None:
        where = (
            f"offense_start_datetime between '{year}-01-01T00:00:00' and '{year}-12-31T23:59:59'"
        )
    while True:
        params = {"$limit": size, "$offset": offset, "$order": "offense_id"}
        if where:
            params["$where"] = where
        url = f"{base}/resource/{SEATTLE_DATASET}.json?{urllib.parse.urlencode(params)}"
        page = _get_json(url, timeout=timeout)
        if not isinstance(page, list):
            msg = f"{url}: expected a JSON list of records, got {str(page)[:200]}"
            raise DownloadError(msg)
        rows.extend(page)
        offset += len(page)
        if progress:
            progress(f"seattle{'' if year is None else f' {year}'}: {offset} records")
        if len(page) < size:
            break
    keys = list(SEATTLE_API_TO_PORTAL)
    extra = sorted(
        {k for r in rows for k in r if k not in SEATTLE_API_TO_PORTAL and not k.startswith(":")}
    )
    keys += extra
    header = [SEATTLE_API_TO_PORTAL.get(k, k) for k in keys]
    name = (
        f"seattle_spd_crime_data_{year}.csv" if year is not None else "seattle_spd_crime_data.csv"
    )
    out = Path(out_dir) / name

    def cells() -> Iterator[list[str]]:
        for r in rows:
            yield ["" if r.get(k) is None else str(r.get(k)) for k in keys]

    _write_csv(out, header, cells())
    return out


def download(
    city: str,
    *,
    years: list[int] | None,
    out_dir: Path,
    base_url: str | None = None,
    page_size: int | None = None,
    timeout: float = 60.0,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """``patrol data download``: the files written."""
    if city == "dc":
        if not years:
            msg = "download --city dc needs --year (DC publishes one layer per year)"
            raise DownloadError(msg)
        return [
            download_dc(
                y,
                out_dir,
                base_url=base_url,
                page_size=page_size,
                timeout=timeout,
                progress=progress,
            )
            for y in years
        ]
    if city == "seattle":
        return [
            download_seattle(
                out_dir,
                year=y,
                base_url=base_url,
                page_size=page_size,
                timeout=timeout,
                progress=progress,
            )
            for y in (years or [None])  # type: ignore[list-item]
        ]
    msg = f"download: unknown city {city!r} (dc or seattle)"
    raise DownloadError(msg)
