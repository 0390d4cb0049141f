"""`patrol nets download | report | build-osm`: real-city networks.

- ``download --bbox W,S,E,N --out FILE``: OSM roads of a box from Overpass.
- ``build-osm --osm FILE --name N [--bbox W,S,E,N] [--city dc|seattle] [--tz ZONE]
  [--dates START:END]``: an ad-hoc scenario from any OSM extract (``patrol nets
  build`` builds the shipped recipes); the time zone from --tz, the city preset or
  the extract's location, never a silent UTC.
- ``report --scenario N``: network report (junctions, edges, km, one-way
  share, connectivity, traffic-count fit) and a PNG of the network with its
  traffic, into a run folder.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from experiments.paths import data_dir, resolve_scenario, scenario_dir
from sumo_nets.recipes import CITY_PRESETS


def register(verbs: argparse._SubParsersAction) -> None:
    d = verbs.add_parser("download", help="download OSM roads of a bbox from the Overpass API")
    d.add_argument(
        "--bbox",
        required=True,
        help="W,S,E,N in degrees (lon/lat); write --bbox=W,S,E,N when W < 0",
    )
    d.add_argument("--out", required=True, help="output .osm or .osm.gz")
    d.add_argument("--url", default=None, help="Overpass interpreter URL")
    d.add_argument("--buildings", action="store_true", help="also fetch buildings")
    d.add_argument("--timeout", type=float, default=300.0, help="seconds")
    d.set_defaults(func=_download)

    b = verbs.add_parser("build-osm", help="build a scenario from any OSM extract")
    b.add_argument("--osm", required=True, help=".osm, .osm.gz, .osm.bz2 or .osm.pbf")
    b.add_argument("--name", required=True, help="scenario name (folder under build/scenarios)")
    b.add_argument("--bbox", default=None, help="W,S,E,N in degrees (--bbox=W,S,E,N if W < 0)")
    add_clock_args(b)
    b.add_argument("--build-dir", default=None, help="default: build/")
    b.add_argument("--data-dir", default=None)
    b.add_argument("--seed", type=int, default=0)
    b.set_defaults(func=_build_osm)

    r = verbs.add_parser("report", help="network report and PNG of a built scenario")
    r.add_argument("--scenario", required=True, help="name under build/scenarios, or a folder")
    r.add_argument("--build-dir", default=None, help="default: build/")
    r.add_argument("--runs-dir", default="runs")
    r.set_defaults(func=_report)


def add_clock_args(p: argparse.ArgumentParser) -> None:
    """--city, --tz, --dates: a build's time zone and date window (sumo_nets.city_settings)."""
    p.add_argument("--city", default=None, choices=sorted(CITY_PRESETS),
                   help="preset: that city's time zone and date window (its shipped recipe's)")  # fmt: skip
    p.add_argument("--tz", default=None, metavar="ZONE",
                   help="IANA time zone (default: the --city preset's, else found from the "
                   "extract's location)")  # fmt: skip
    p.add_argument("--dates", default=None, metavar="START:END",
                   help="inclusive local dates of the episodes and risk tables (default: the "
                   "--city preset's, else 2024-01-01:2024-12-31)")  # fmt: skip


def _download(args: argparse.Namespace) -> int:
    from sumo_nets import overpass

    t0 = time.perf_counter()
    out = overpass.download(
        args.bbox,
        args.out,
        url=args.url or overpass.OVERPASS_URL,
        buildings=args.buildings,
        timeout_s=args.timeout,
    )
    print(f"wrote {out} ({out.stat().st_size} bytes) in {time.perf_counter() - t0:.1f} s")
    print("© OpenStreetMap contributors, ODbL 1.0 — credit it wherever the data is used")
    return 0


def _build_osm(args: argparse.Namespace) -> int:
    from sumo_nets import osm

    t0 = time.perf_counter()
    path = osm.build_from_file(
        Path(args.osm),
        name=args.name,
        bbox=args.bbox,
        out_dir=scenario_dir(args.name, args.build_dir),
        data_dir=data_dir(args.data_dir),
        seed=args.seed,
        city=args.city,
        tz=args.tz,
        dates=args.dates,
    )
    print(f"built {path.parent} in {time.perf_counter() - t0:.1f} s: {clock_line(path)}")
    return 0


def clock_line(scenario_yaml: Path) -> str:
    """The built scenario's time zone and date window, as the user should check them."""
    from patrol_io.scenario_file import read_scenario_file

    doc = read_scenario_file(scenario_yaml)
    w = doc["date_window"]
    return f"time zone {doc['timezone']}, dates {w['start']}..{w['end']}"


def _report(args: argparse.Namespace) -> int:
    from experiments.runinfo import write_run_info
    from patrol_io.scenario_file import read_scenario_file, scenario_file
    from sumo_nets import netreport

    folder = resolve_scenario(args.scenario, args.build_dir)
    doc = read_scenario_file(folder)
    name = str(doc["name"])
    out = Path(args.runs_dir) / "nets" / name
    report, png = netreport.report_scenario(folder, out)
    write_run_info(
        out,
        config={"scenario": name, "folder": str(folder)},
        seed=(doc.get("build") or {}).get("seed"),
        inputs=[folder / doc["net"], folder / doc["routes"][0], scenario_file(folder)],
    )
    print(netreport.summary_line(name, report))
    print(f"wrote {out / 'network_report.json'} and {png}")
    return 0
