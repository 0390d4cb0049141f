"""`patrol data ingest` and `patrol data download` (other data verbs: data_risk.py)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "ingest",
        help="raw DC MPD / Seattle SPD / synthetic crime files -> incidents.parquet",
        description=(
            "Read raw crime files into the one incident schema (docs/incidents.md). Writes "
            "OUT, <stem>.quarantine.parquet (rejected rows with a reason) and "
            "<stem>.summary.json beside it."
        ),
    )
    p.add_argument("--city", required=True, choices=["dc", "seattle", "synthetic"])
    p.add_argument(
        "--input",
        nargs="+",
        required=True,
        metavar="FILE_OR_DIR",
        help="raw files (.csv/.tsv, optionally .gz); a directory stands for its files",
    )
    p.add_argument("--out", required=True, help="incidents parquet to write")
    p.add_argument("--data-dir", default=None, help="real data (boundary files); see README")
    p.add_argument(
        "--boundary",
        default=None,
        help="polygon file for the out-of-area check (default: the city's own; synthetic: none)",
    )
    p.add_argument("--strict", action="store_true", help="any quarantined row is an error (exit 3)")
    p.add_argument(
        "--max-report-lag-days",
        type=float,
        default=None,
        help="an occurrence earlier than this before the report is not used as the time "
        "(default 365)",
    )
    p.set_defaults(func=_ingest)

    d = verbs.add_parser(
        "download",
        help="fetch raw crime files from DC Open Data / Seattle Open Data (needs internet)",
    )
    d.add_argument("--city", required=True, choices=["dc", "seattle"])
    d.add_argument("--year", type=int, action="append", help="year(s) to fetch (repeatable)")
    d.add_argument("--out-dir", default="data/raw", help="where the raw files go")
    d.add_argument("--base-url", default=None, help="service root (for mirrors and tests)")
    d.add_argument("--page-size", type=int, default=None, help="records per request")
    d.add_argument("--timeout", type=float, default=60.0, help="seconds per request")
    d.set_defaults(func=_download)


def _print_summary(summary: dict, paths: dict[str, Path]) -> None:
    print(
        f"{summary['city']}: {summary['rows_read']} rows read, {summary['rows_kept']} kept, "
        f"{summary['rows_quarantined']} quarantined"
    )
    for reason, count in summary["quarantined_by_reason"].items():
        print(f"  quarantined {reason}: {count}")
    dst = summary["dst"]
    amb = dst["ambiguous_occurred"] + dst["ambiguous_reported"]
    gap = dst["nonexistent_occurred"] + dst["nonexistent_reported"]
    if amb or gap:
        print(f"  DST: {amb} times in a repeated hour, {gap} in a skipped hour ({dst['rule']})")
    for path, basis in summary.get("time_basis", {}).items():
        if basis.get("basis", "utc") != "utc":
            print(
                f"  {path}: times read as local time (SHIFT agrees "
                f"{basis['shift_agreement_if_local']:.1%} that way, "
                f"{basis['shift_agreement_if_utc']:.1%} as UTC)"
            )
    for skipped in summary.get("skipped_files", []):
        print(f"  skipped {skipped['path']}: not a crime file of this city")
    for name, path in paths.items():
        print(f"  wrote {name}: {path}")


def _ingest(args: argparse.Namespace) -> int:
    from forecasting.incidents.ingest import StrictQuarantineError, ingest, write_outputs

    kw = {}
    if args.max_report_lag_days is not None:
        kw["max_report_lag_days"] = args.max_report_lag_days
    try:
        result = ingest(
            args.city,
            args.input,
            data_dir=args.data_dir,
            boundary=args.boundary,
            strict=args.strict,
            **kw,
        )
    except StrictQuarantineError as exc:
        # Write the quarantine and the summary (so the rows can be inspected), not the incidents.
        paths = write_outputs(exc.result, args.out, incidents=False)  # type: ignore[attr-defined]
        _print_summary(exc.result.summary, paths)  # type: ignore[attr-defined]
        print(f"patrol data ingest: error: {exc}")
        return 3
    result.summary["provenance"] = _provenance(result.summary)
    paths = write_outputs(result, args.out)
    _print_summary(result.summary, paths)
    return 0


def _provenance(summary: dict) -> dict:
    """What a run folder keeps (docs/architecture.md): command, code version, packages, input hashes."""
    import sys

    from experiments.runinfo import git_sha, package_versions, sha256_file

    files = [f["path"] for f in summary.get("files", [])]
    return {
        "command": sys.argv,
        "git_sha": git_sha(),
        "versions": package_versions(),
        "inputs_sha256": {f: sha256_file(f) for f in files},
    }


def _download(args: argparse.Namespace) -> int:
    from forecasting.incidents.download import download

    written = download(
        args.city,
        years=args.year,
        out_dir=Path(args.out_dir),
        base_url=args.base_url,
        page_size=args.page_size,
        timeout=args.timeout,
        progress=print,
    )
    print(json.dumps({"written": [str(p) for p in written]}, indent=2))
    return 0
