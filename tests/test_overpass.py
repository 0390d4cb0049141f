"""`patrol nets download` against a local Overpass stand-in (never the internet)."""

from __future__ import annotations

import gzip
import subprocess
import sys
import threading
import urllib.parse
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from testkit import need

TRIANGLE = "seattle/network/osm/seattle_osm_seattle_triangle.osm"
BBOX = "-122.3417,47.6127,-122.3322,47.6277"


class _Overpass(BaseHTTPRequestHandler):
    """Answers POST /api/interpreter like Overpass: OSM XML, or the error in ``mode``."""

    body: bytes = b""
    mode: str = "ok"
    queries: list[str] = []

    def do_POST(self) -> None:  # noqa: N802 (http.server API)
        length = int(self.headers.get("Content-Length", "0"))
        form = urllib.parse.parse_qs(self.rfile.read(length).decode())
        type(self).queries.append(form.get("data", [""])[0])
        if self.mode == "busy":
            self._send(429, b"<html><body>Too Many Requests</body></html>", "text/html")
        elif self.mode == "html":
            self._send(200, b"<html><body>maintenance</body></html>", "text/html")
        elif self.mode == "remark":
            doc = (
                b'<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6">\n'
                b'<remark> runtime error: Query timed out in "query" at line 1 after 181 '
                b"seconds. </remark>\n</osm>\n"
            )
            self._send(200, doc, "application/osm3s+xml")
        else:
            self._send(200, self.body, "application/osm3s+xml")

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:  # quiet
        pass


@pytest.fixture
def server(data: Path) -> Iterator[tuple[str, type[_Overpass]]]:
    body = need(data, TRIANGLE).read_bytes()
    handler = type("H", (_Overpass,), {"body": body, "queries": []})
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}/api/interpreter", handler
    finally:
        httpd.shutdown()
        httpd.server_close()


def test_query_asks_for_roads_fuel_and_all_their_nodes() -> None:
    from sumo_nets.osm import parse_bbox
    from sumo_nets.overpass import overpass_query

    q = overpass_query(parse_bbox(BBOX), buildings=True)
    assert "(47.6127000,-122.3417000,47.6277000,-122.3322000)" in q  # S,W,N,E
    assert 'way["highway"]' in q and '"amenity"="fuel"' in q and 'way["building"]' in q
    assert "(._;>;);out body;" in q and q.startswith("[out:xml]")


@pytest.mark.realdata
def test_download_then_build(server: tuple[str, type[_Overpass]], tmp_path: Path) -> None:
    from sumo_nets import osm, overpass

    url, handler = server
    out = overpass.download(BBOX, tmp_path / "triangle.osm.gz", url=url)
    assert gzip.decompress(out.read_bytes()) == handler.body
    assert "47.6127000,-122.3417000" in handler.queries[0]
    path = osm.build_from_file(
        out, name="tri", bbox=None, out_dir=tmp_path / "tri", seed=0,
        recipe={"traffic": {"mode": "random", "peak_density": 2.0}, "min_scc_share": 0.3},
    )  # fmt: skip
    assert (path.parent / "tri.net.xml").exists()


@pytest.mark.realdata
def test_download_cli(server: tuple[str, type[_Overpass]], tmp_path: Path) -> None:
    url, _ = server
    res = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "nets", "download", f"--bbox={BBOX}",
         "--out", str(tmp_path / "t.osm"), "--url", url],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "OpenStreetMap contributors" in res.stdout
    assert (tmp_path / "t.osm").read_text().rstrip().endswith("</osm>")


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("mode", "words"),
    [("busy", "HTTP 429"), ("html", "did not answer OSM XML"), ("remark", "gave up")],
)
def test_overpass_errors_are_clear(
    server: tuple[str, type[_Overpass]], tmp_path: Path, mode: str, words: str
) -> None:
    from sumo_nets import overpass

    url, handler = server
    handler.mode = mode
    with pytest.raises(overpass.OverpassError, match=words):
        overpass.download(BBOX, tmp_path / "x.osm", url=url)
    assert not (tmp_path / "x.osm").exists()


def test_too_big_a_box_and_no_server(tmp_path: Path) -> None:
    from sumo_nets import overpass

    with pytest.raises(overpass.OverpassError, match="deg²"):
        overpass.download("-123,47,-122,48", tmp_path / "x.osm", url="http://127.0.0.1:9/")
    with pytest.raises(overpass.OverpassError, match="cannot reach"):
        overpass.download(BBOX, tmp_path / "x.osm", url="http://127.0.0.1:9/api", timeout_s=5)
