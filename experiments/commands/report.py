"""`patrol experiments report`: every experiment folder on one offline page (:mod:`experiments.study_report`)."""

from __future__ import annotations

import argparse


def register(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "report",
        help="gather RUNS_DIR/experiments/*/ into RUNS_DIR/report/index.html and report.md",
    )
    p.add_argument("--runs-dir", default="runs")
    p.set_defaults(func=_report)


def _report(args: argparse.Namespace) -> int:
    from experiments.study_report import build_report

    index, md = build_report(args.runs_dir)
    print(f"report: {index}\n        {md}")
    return 0
