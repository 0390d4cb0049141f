"""`patrol data download` against a local server that answers like the portals, paging included.

The server (http.server in a thread on 127.0.0.1) serves rows of the shared
files: an ArcGIS MapServer for DC (layer list by name, resultOffset paging,
exceededTransferLimit, dates as epoch milliseconds) and a Socrata resource for
Seattle ($limit/$offset/$order/$where, API field names, nulls omitted). What
the client writes must ingest to the same incidents as the original rows.
"""

from __future__ import annotations

import csv
import gzip
import json
import re
import threading
import urllib.parse
from collections.abc import Iterator
from datetime import UTC, datetime
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
from testkit import write_rows

from experiments.cli import main
from forecasting.incidents.download import SEATTLE_API_TO_PORTAL, DownloadError, download_dc
from forecasting.incidents.ingest import ingest

pytestmark = pytest.mark.realdata

DC_NUMERIC = {"X", "Y", "XBLOCK", "YBLOCK", "LATITUDE", "LONGITUDE"}
DC_DATES = {"REPORT_DAT", "START_DATE", "END_DATE"}
COMPARE = ["incident_id", "time", "occurred", "reported", "offense_code", "severity", "lat", "lon"]


def read_rows(path: Path, n: int) -> tuple[list[str], list[list[str]]]:
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [r for _, r in zip(range(n), reader, strict=False)]
    return header, rows


class PortalServer:
    """A local stand-in for the DC MapServer and the Seattle Socrata API."""

    def __init__(self, dc: list[dict[str, Any]], dc_fields: list[str], sea: list[dict[str, Any]]):
        self.dc, self.dc_fields, self.sea = dc, dc_fields, sea
        self.requests: list[str] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:  # keep test output quiet
                pass

            def do_GET(self) -> None:
                server.requests.append(self.path)
                url = urllib.parse.urlparse(self.path)
                q = dict(urllib.parse.parse_qsl(url.query))
                status, body = server.answer(url.path, q)
                raw = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(raw)))
                self.end_headers()
                self.wfile.write(raw)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def answer(self, path: str, q: dict[str, str]) -> tuple[int, Any]:
        if path == "/FEEDS/MPD/MapServer":
            layers = [
                {"id": 41, "name": "Crime Incidents - 2026"},
                {"id": 7, "name": "Crime Incidents - 2025"},
                {"id": 6, "name": "Crime Incidents - 2024"},
                {"id": 39, "name": "Crime Incidents - Last 30 Days"},
            ]
            return 200, {"layers": layers}
        if path == "/FEEDS/MPD/MapServer/6/query":
            start = int(q.get("resultOffset", 0))
            size = min(int(q.get("resultRecordCount", 1000)), 1000)  # maxRecordCount
            page = self.dc[start : start + size]
            fields = [
                {
                    "name": f,
                    "type": "esriFieldTypeDate"
                    if f in DC_DATES
                    else "esriFieldTypeDouble"
                    if f in DC_NUMERIC
                    else "esriFieldTypeString",
                }
                for f in self.dc_fields
            ]
            return 200, {
                "fields": fields,
                "features": [{"attributes": a} for a in page],
                "exceededTransferLimit": start + size < len(self.dc),
            }
        if path == "/resource/tazs-3rd5.json":
            rows = self.sea
            m = re.match(
                r"offense_start_datetime between '([^']+)' and '([^']+)'", q.get("$where", "")
            )
            if m:
                rows = [
                    r
                    for r in rows
                    if m.group(1) <= r.get("offense_start_datetime", "") <= m.group(2)
                ]
            rows = sorted(rows, key=lambda r: r[q.get("$order", "offense_id")])
            start, size = int(q.get("$offset", 0)), int(q.get("$limit", 1000))
            return 200, rows[start : start + size]
        return 404, {"error": "not found"}

    def __enter__(self) -> PortalServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def _epoch_ms(v: str) -> int | None:
    if not v:
        return None
    t = datetime.strptime(v, "%Y/%m/%d %H:%M:%S+00").replace(tzinfo=UTC)
    return int(t.timestamp() * 1000)


def dc_records(header: list[str], rows: list[list[str]]) -> Iterator[dict[str, Any]]:
    for r in rows:
        rec: dict[str, Any] = {}
        for h, v in zip(header, r, strict=True):
            if h in DC_DATES:
                rec[h] = _epoch_ms(v)
            elif h in DC_NUMERIC:
                rec[h] = float(v) if v else None
            else:
                rec[h] = v or None
        yield rec


def sea_records(header: list[str], rows: list[list[str]]) -> list[dict[str, Any]]:
    to_api = {v: k for k, v in SEATTLE_API_TO_PORTAL.items()}
    return [{to_api[h]: v for h, v in zip(header, r, strict=True) if v != ""} for r in rows]


@pytest.fixture(scope="module")
def portal(data: Path) -> Iterator[tuple[PortalServer, dict[str, Path]]]:
    h_dc, r_dc = read_rows(data / "dc/crime/dc_crime_incidents_2024.csv.gz", 2500)
    h_se, r_se = read_rows(data / "seattle/crime/seattle_spd_crime_data_2018.csv.gz", 1200)
    h_s17, r_s17 = read_rows(data / "seattle/crime/seattle_spd_crime_data_2017.csv.gz", 300)
    originals = {"dc": r_dc, "sea": r_se}
    server = PortalServer(
        list(dc_records(h_dc, r_dc)), h_dc, sea_records(h_se, r_se) + sea_records(h_s17, r_s17)
    )
    with server:
        yield server, {"dc_header": h_dc, "sea_header": h_se, **originals}  # type: ignore[misc]


def test_dc_download_pages_and_ingests_like_the_original(
    portal: tuple[PortalServer, dict[str, Any]], data: Path, tmp_path: Path
) -> None:
    server, orig = portal
    server.requests.clear()
    rc = main(
        [
            "data",
            "download",
            "--city",
            "dc",
            "--year",
            "2024",
            "--base-url",
            server.url,
            "--out-dir",
            str(tmp_path),
            "--page-size",
            "1000",
        ]
    )
    assert rc == 0
    out = tmp_path / "dc_crime_incidents_2024.csv"
    queries = [r for r in server.requests if "/query" in r]
    assert len(queries) == 3  # 2500 records, 1000 per page
    with open(out, newline="", encoding="utf-8") as fh:
        got = list(csv.reader(fh))
    assert got[0] == orig["dc_header"] and len(got) == 2501
    assert got[1][orig["dc_header"].index("REPORT_DAT")] == orig["dc"][0][3]
    want = ingest(
        "dc", [write_rows(tmp_path / "orig.csv", orig["dc_header"], orig["dc"])], data_dir=data
    )
    have = ingest("dc", [out], data_dir=data)
    assert have.incidents.select(COMPARE).equals(want.incidents.select(COMPARE))
    assert have.summary["quarantined_by_reason"] == want.summary["quarantined_by_reason"]


def test_seattle_download_year_paged(
    portal: tuple[PortalServer, dict[str, Any]], data: Path, tmp_path: Path
) -> None:
    server, orig = portal
    server.requests.clear()
    rc = main(
        [
            "data",
            "download",
            "--city",
            "seattle",
            "--year",
            "2018",
            "--base-url",
            server.url,
            "--out-dir",
            str(tmp_path),
            "--page-size",
            "500",
        ]
    )
    assert rc == 0
    pages = [r for r in server.requests if r.startswith("/resource/")]
    assert len(pages) == 3  # 1200 rows of 2018 (the 2017 rows are filtered out by $where)
    out = tmp_path / "seattle_spd_crime_data_2018.csv"
    with open(out, newline="", encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    assert header == orig["sea_header"]
    want = ingest(
        "seattle",
        [write_rows(tmp_path / "orig.csv", orig["sea_header"], orig["sea"])],
        data_dir=data,
    )
    have = ingest("seattle", [out], data_dir=data)
    a = want.incidents.select(COMPARE).to_pandas().sort_values("incident_id").reset_index(drop=True)
    b = have.incidents.select(COMPARE).to_pandas().sort_values("incident_id").reset_index(drop=True)
    assert len(a) > 1000
    assert a.equals(b)


def test_unknown_year_and_bad_url_give_clear_errors(
    portal: tuple[PortalServer, dict[str, Any]], tmp_path: Path
) -> None:
    server, _ = portal
    with pytest.raises(DownloadError, match="Crime Incidents - 1999"):
        download_dc(1999, tmp_path, base_url=server.url)
    with pytest.raises(DownloadError, match="HTTP 404"):
        download_dc(2024, tmp_path, base_url=server.url + "/wrong")
    assert not list(tmp_path.glob("*.part"))
