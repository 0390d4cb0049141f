"""Verbs of stage ``data`` after the ingest: synth, zones, snap, risk, tensors, explore.

Each reads files and writes files (see docs/risk.md); the work is in
:mod:`forecasting.pipeline` and the modules it calls.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from experiments.paths import data_dir as resolve_data_dir
from experiments.runinfo import write_run_info
from forecasting.space.defaults import DEFAULT_BANDWIDTH_M, DEFAULT_H3_RES, DEFAULT_MAX_SNAP_M


def _bbox(text: str) -> tuple[float, float, float, float]:
    parts = [float(v) for v in text.split(",")]
    if len(parts) != 4:
        msg = f"--bbox {text!r}: give W,S,E,N (min_lon,min_lat,max_lon,max_lat) in degrees"
        raise argparse.ArgumentTypeError(msg)
    return parts[0], parts[1], parts[2], parts[3]


def _synth(args: argparse.Namespace) -> int:
    from forecasting.pipeline import synthetic_incidents_for_scenario

    extra: dict[str, Any] = {}
    if args.mean_daily is not None:
        extra["mean_daily_incidents"] = args.mean_daily
    if args.branching is not None:
        extra["branching_ratio"] = args.branching
    if not args.scenario_dir and not args.bbox:
        msg = "patrol data synth needs --scenario-dir DIR or --bbox W,S,E,N"
        raise ValueError(msg)
    paths = synthetic_incidents_for_scenario(
        args.scenario_dir,
        bbox=args.bbox,
        timezone=args.timezone,
        start=args.start,
        end=args.end,
        seed=args.seed,
        out_csv=args.out,
        **extra,
    )
    print(
        f"wrote synthetic incidents ({args.start} .. {args.end}, seed {args.seed}) to {paths['csv']}"
    )
    return 0


def _zones(args: argparse.Namespace) -> int:
    from forecasting.pipeline import zones_for
    from patrol_io.risk_tables import write_table

    zones = zones_for(
        scenario_dir=args.scenario_dir,
        city=args.city,
        level=args.level,
        h3_res=args.h3_res,
        data_dir=resolve_data_dir(args.data_dir),
    )
    out = Path(args.out)
    net = None
    if args.adjacency == "roads":
        from forecasting.pipeline import read_scenario
        from forecasting.space.net_geometry import read_net

        if not args.scenario_dir:
            msg = "--adjacency roads needs --scenario-dir (the SUMO net)"
            raise ValueError(msg)
        net = read_net(Path(args.scenario_dir) / str(read_scenario(args.scenario_dir)["net"]))
    zones.save(out / "zones.parquet")
    adj = zones.adjacency_table(method=args.adjacency, net=net)
    write_table(adj, out / "zone_adjacency.parquet")
    print(f"{len(zones.zone_ids)} {zones.kind} zones, {len(adj) // 2} adjacent pairs -> {out}")
    return 0


def _snap(args: argparse.Namespace) -> int:
    from forecasting.pipeline import read_incidents, read_scenario
    from forecasting.space.net_geometry import read_net
    from forecasting.space.snap import snap_incidents
    from patrol_io.risk_tables import write_table

    spec = read_scenario(args.scenario_dir)
    net = read_net(Path(args.scenario_dir) / str(spec["net"]))
    res = snap_incidents(read_incidents(args.incidents), net, max_distance_m=args.max_distance)
    out = write_table(res.table.drop(columns=["x", "y"]), args.out)
    print(json.dumps({"max_distance_m": res.max_distance_m, **res.counts}))
    print(f"wrote {out}")
    return 0


def _risk(args: argparse.Namespace) -> int:
    from forecasting.pipeline import risk_from_incidents
    from patrol_io.scenario_file import scenario_file
    from sumo_nets.zone_polys import refresh_zone_polygons

    res = risk_from_incidents(
        args.scenario_dir,
        args.incidents,
        fit_start=args.fit_start,
        fit_end=args.fit_end,
        window_start=args.window_start,
        window_end=args.window_end,
        h3_res=args.h3_res,
        out_dir=args.out_dir,
        max_snap_m=args.max_distance,
        bandwidth_m=args.bandwidth,
        shrink_weeks=args.shrink_weeks,
    )
    out_dir = res.paths["zone_risk"].parent
    polys = refresh_zone_polygons(args.scenario_dir, written=res.paths["zone_risk"])
    res.summary["zones_poly"] = polys
    write_run_info(
        out_dir,
        config={k: v for k, v in vars(args).items() if k != "func"},
        seed=None,
        inputs=[args.incidents, scenario_file(args.scenario_dir)],
        extra={"summary": res.summary},
    )
    print(json.dumps(res.summary, indent=2))
    return 0


def _tensors(args: argparse.Namespace) -> int:
    from forecasting.pipeline import tensors_from_incidents

    path = tensors_from_incidents(
        args.incidents,
        out=args.out,
        start=args.start,
        end=args.end,
        timezone=args.timezone,
        scenario_dir=args.scenario_dir,
        city=args.city,
        level=args.level,
        h3_res=args.h3_res,
        data_dir=resolve_data_dir(args.data_dir),
    )
    print(f"wrote {path}")
    return 0


def _explore(args: argparse.Namespace) -> int:
    from forecasting.incidents.explore import explore

    out = explore(
        args.city,
        incidents_parquet=args.incidents,
        out_dir=args.out,
        data_dir=resolve_data_dir(args.data_dir),
    )
    write_run_info(
        out,
        config={k: v for k, v in vars(args).items() if k != "func"},
        seed=None,
        inputs=[args.incidents] if args.incidents else [],
    )
    print(f"wrote figures and tables to {out}")
    print((out / "claims.md").read_text())
    return 0


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser("synth", help="synthetic incident log in the DC MPD CSV schema")
    p.add_argument("--scenario-dir", help="built scenario: bbox and block points from its net")
    p.add_argument("--bbox", type=_bbox, help="W,S,E,N degrees (instead of --scenario-dir)")
    p.add_argument("--start", required=True, help="first local date, e.g. 2024-01-01")
    p.add_argument("--end", required=True, help="last local date (inclusive)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--timezone",
        default=None,
        help="default: the scenario's, else America/New_York (SynthParams)",
    )
    p.add_argument("--mean-daily", type=float, default=None, help="expected incidents per day")
    p.add_argument("--branching", type=float, default=None, help="Hawkes branching ratio (<1)")
    p.add_argument("--out", required=True, help="CSV (.csv or .csv.gz)")
    p.set_defaults(func=_synth)

    p = verbs.add_parser("zones", help="zones (H3 or admin) and their adjacency for the forecaster")
    p.add_argument("--scenario-dir", help="H3 cells over this scenario's drivable edges")
    p.add_argument("--city", choices=["dc", "seattle"], help="city zones (outline or admin units)")
    p.add_argument(
        "--level",
        default="h3",
        help="h3 | ward | ward2012 | psa | district | neighborhood_cluster (dc) | beat | mcpp",
    )
    p.add_argument("--h3-res", type=int, default=DEFAULT_H3_RES)
    p.add_argument("--adjacency", default="auto", choices=["auto", "hex", "boundary", "roads"])
    p.add_argument("--data-dir", default=None)
    p.add_argument("--out", required=True, help="folder: zones.parquet, zone_adjacency.parquet")
    p.set_defaults(func=_zones)

    p = verbs.add_parser("snap", help="snap incidents to the nearest drivable SUMO edge")
    p.add_argument("--scenario-dir", required=True)
    p.add_argument("--incidents", required=True, help="incidents.parquet from `patrol data ingest`")
    p.add_argument(
        "--max-distance",
        type=float,
        default=DEFAULT_MAX_SNAP_M,
        help="metres (default %(default)s)",
    )
    p.add_argument("--out", required=True, help="snap.parquet")
    p.set_defaults(func=_snap)

    p = verbs.add_parser("risk", help="zone_risk / edge_zone / edge_risk from historical rates")
    p.add_argument("--scenario-dir", required=True)
    p.add_argument("--incidents", required=True)
    p.add_argument("--fit-start", required=True, help="first local date of the fit (training)")
    p.add_argument("--fit-end", required=True, help="last local date of the fit (inclusive)")
    p.add_argument("--window-start", default=None, help="default: scenario date_window")
    p.add_argument("--window-end", default=None)
    p.add_argument("--h3-res", type=int, default=DEFAULT_H3_RES)
    p.add_argument(
        "--max-distance", type=float, default=DEFAULT_MAX_SNAP_M, help="snapping distance, metres"
    )
    p.add_argument(
        "--bandwidth", type=float, default=DEFAULT_BANDWIDTH_M, help="KDE bandwidth, metres"
    )
    p.add_argument(
        "--shrink-weeks",
        type=float,
        default=0.0,
        help="pull sparse hour-of-week cells toward zone mean x city profile (pseudo-weeks)",
    )
    p.add_argument("--out-dir", default=None, help="default: <scenario-dir>/risk")
    p.set_defaults(func=_risk)

    p = verbs.add_parser(
        "tensors", help="zone x hour tensor (HourlyTensor .npz) for the forecaster"
    )
    p.add_argument("--incidents", required=True)
    p.add_argument("--scenario-dir", default=None)
    p.add_argument("--city", choices=["dc", "seattle"], default=None)
    p.add_argument("--level", default="h3")
    p.add_argument("--h3-res", type=int, default=DEFAULT_H3_RES)
    p.add_argument("--start", required=True, help="first local date")
    p.add_argument("--end", required=True, help="last local date (inclusive)")
    p.add_argument("--timezone", default=None)
    p.add_argument("--data-dir", default=None)
    p.add_argument("--out", required=True, help="tensor .npz (zones beside it)")
    p.set_defaults(func=_tensors)

    p = verbs.add_parser("explore", help="figures and the study-claims table for a city")
    p.add_argument("--city", required=True, choices=["dc", "seattle", "synthetic"])
    p.add_argument(
        "--incidents", default=None, help="incidents.parquet (default: ingest the shared file)"
    )
    p.add_argument("--data-dir", default=None)
    p.add_argument("--out", required=True, help="output folder (PNG, CSV, Markdown)")
    p.set_defaults(func=_explore)
