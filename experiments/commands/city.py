"""`patrol city add`: an OSM extract and a crime file to a trainable scenario (experiments.city).

Each step is also its own command (`patrol nets build-osm`, `patrol data ingest`,
`patrol data risk`, `patrol nets traffic`); this one runs them in order and
reports what they made.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments.city import RISK_MODES
from experiments.commands.nets_real import add_clock_args
from experiments.paths import data_dir, scenario_dir
from experiments.runinfo import write_run_info
from patrol_io.shifts import SHIFTS


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "add",
        help="OSM extract + crime file -> scenario with risk tables and a traffic recording",
        description="Build the scenario, ingest and snap the crime data, fit hour-of-week risk "
        "tables, record the background traffic (traffic='replay') and report what was made. "
        "Without crime data, --risk synthetic|uniform must be chosen.",
    )
    p.add_argument("--osm", required=True, help=".osm, .osm.gz, .osm.bz2 or .osm.pbf")
    p.add_argument("--name", required=True, help="scenario name (folder under build/scenarios)")
    p.add_argument("--crime", nargs="+", default=[], metavar="FILE",
                   help="raw crime files (DC MPD / Seattle SPD CSV) covering the area")  # fmt: skip
    p.add_argument("--city-schema", default=None, choices=["dc", "seattle"],
                   help="the crime files' schema (patrol data ingest --city)")  # fmt: skip
    p.add_argument("--risk", default=None, choices=RISK_MODES,
                   help="hour-of-week (default with --crime); without crime data choose "
                   "synthetic (a synthetic incident log) or uniform (flat risk)")  # fmt: skip
    p.add_argument("--fit-start", default=None, help="first date of the fit (default: the "
                   "365 days before the date window)")  # fmt: skip
    p.add_argument("--fit-end", default=None, help="last date of the fit (inclusive)")
    p.add_argument("--bbox", default=None, help="W,S,E,N in degrees (--bbox=W,S,E,N if W < 0)")
    add_clock_args(p)
    p.add_argument("--traffic-shift", nargs="+", default=list(SHIFTS), choices=list(SHIFTS),
                   help="shifts to record for traffic='replay' (default: all)")  # fmt: skip
    p.add_argument("--traffic-hours", type=float, default=None,
                   help="record only the first hours of each shift")  # fmt: skip
    p.add_argument("--build-dir", default=None, help="default: build/")
    p.add_argument("--data-dir", default=None, help="boundary files of the crime schema's city")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_add)


def _add(args: argparse.Namespace) -> int:
    from experiments.city import CityRequest, add_city, report_lines  # light: imports inside

    req = CityRequest(
        osm=Path(args.osm), name=args.name, out_dir=scenario_dir(args.name, args.build_dir),
        crime=[Path(c) for c in args.crime], crime_schema=args.city_schema, risk=args.risk,
        fit_start=args.fit_start, fit_end=args.fit_end, bbox=args.bbox, city=args.city,
        tz=args.tz, dates=args.dates, shifts=tuple(args.traffic_shift),
        traffic_hours=args.traffic_hours, data_dir=data_dir(args.data_dir), seed=args.seed,
    )  # fmt: skip
    req.risk_mode()  # refuse a bad combination before anything is built
    report = add_city(req)
    risk_dir = Path(report["folder"]) / "risk"  # as `patrol data risk` does: its provenance
    write_run_info(risk_dir, config={k: v for k, v in vars(args).items() if k != "func"},
                   seed=args.seed, inputs=[req.osm, *req.crime],
                   extra={"city_report": report})  # fmt: skip
    for line in report_lines(report):
        print(line)
    return 0
