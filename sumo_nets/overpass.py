"""Download an OSM extract of a bounding box from the Overpass API (for users with internet).

The query asks for every ``highway=*`` way in the box, fuel stations
(``amenity=fuel``) and, optionally, buildings, with all their nodes
(``(._;>;)``), as OSM XML that :mod:`sumo_nets.osm` builds from. Tests run
it against a local HTTP server; nothing here runs at import or build time.
"""

from __future__ import annotations

import gzip
import shutil
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

from sumo_nets.osm import Bbox, parse_bbox

OVERPASS_URL = "https://overpass-api.de/api/interpreter"
# Overpass refuses or times out on big boxes; ~0.25 deg² is a large city centre.
MAX_AREA_DEG2 = 0.25
USER_AGENT = "patrol-testbed (https://github.com/; SUMO scenario builder)"


class OverpassError(ValueError):
    """The Overpass request failed or returned something that is not OSM XML."""


def overpass_query(bbox: Bbox, *, buildings: bool = False, timeout_s: int = 180) -> str:
    """Overpass QL for the roads (and fuel stations, buildings) in ``bbox`` (W,S,E,N)."""
    w, s, e, n = bbox
    box = f"({s:.7f},{w:.7f},{n:.7f},{e:.7f})"  # Overpass order: south, west, north, east
    parts = [
        f'way["highway"]{box};',
        f'node["amenity"="fuel"]{box};',
        f'way["amenity"="fuel"]{box};',
    ]
    if buildings:
        parts.append(f'way["building"]{box};')
    return f"[out:xml][timeout:{timeout_s}];({''.join(parts)});(._;>;);out body;"


def download(
    bbox: str | Bbox,
    out_path: str | Path,
    *,
    url: str = OVERPASS_URL,
    buildings: bool = False,
    timeout_s: float = 300.0,
    max_area_deg2: float = MAX_AREA_DEG2,
) -> Path:
    """POST the query to ``url`` and write the answer to ``out_path`` (gzip if it ends in .gz)."""
    box = parse_bbox(bbox)
    assert box is not None
    area = (box[2] - box[0]) * (box[3] - box[1])
    if area > max_area_deg2:
        msg = (
            f"bbox {','.join(str(v) for v in box)} covers {area:.3f} deg², more than the "
            f"{max_area_deg2} deg² Overpass serves reliably; split it, or download a regional "
            "extract (e.g. Geofabrik .osm.pbf) and use `patrol nets build --osm FILE --bbox …`"
        )
        raise OverpassError(msg)
    query = overpass_query(box, buildings=buildings, timeout_s=int(timeout_s))
    data = urllib.parse.urlencode({"data": query}).encode()
    req = urllib.request.Request(url, data=data, headers={"User-Agent": USER_AGENT})
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            head = resp.read(4096)
            _check_head(head, url)
            opener = gzip.open if out.suffix == ".gz" else open
            with opener(tmp, "wb") as fh:
                fh.write(head)
                shutil.copyfileobj(resp, fh)
    except urllib.error.HTTPError as exc:
        body = exc.read(600).decode("utf-8", "replace")
        hint = " (rate limited: wait a minute and retry)" if exc.code == 429 else ""
        msg = f"Overpass at {url} answered HTTP {exc.code}{hint}: {body.strip()[:300]}"
        raise OverpassError(msg) from exc
    except urllib.error.URLError as exc:
        msg = f"cannot reach Overpass at {url}: {exc.reason}; check the connection or --url"
        raise OverpassError(msg) from exc
    _check_complete(tmp, url)
    tmp.replace(out)
    return out


def _check_head(head: bytes, url: str) -> None:
    text = head.decode("utf-8", "replace")
    if "<osm" not in text:
        msg = f"Overpass at {url} did not answer OSM XML; it began: {text.strip()[:200]!r}"
        raise OverpassError(msg)


def _check_complete(path: Path, url: str) -> None:
    """Overpass reports timeouts and memory errors in a <remark>, with HTTP 200."""
    opener = gzip.open if path.suffix == ".part" and path.name.endswith(".gz.part") else open
    with opener(path, "rb") as fh:
        data = fh.read()
    text = data[-2000:].decode("utf-8", "replace")
    if "<remark>" in text and ("runtime error" in text or "timed out" in text):
        path.unlink()
        remark = text.split("<remark>", 1)[1].split("</remark>", 1)[0].strip()
        msg = f"Overpass at {url} gave up: {remark[:300]}; try a smaller bbox"
        raise OverpassError(msg)
    if b"</osm>" not in data[-200:]:
        path.unlink()
        msg = f"Overpass answer from {url} is truncated (no closing </osm>); retry"
        raise OverpassError(msg)
