"""`lqtrack report LOG... -o DIR`: metrics.json, PNG figures and a table of the metrics."""

from __future__ import annotations

import argparse
from pathlib import Path

from lqtrack.commands import output_dir
from lqtrack.report.summary import format_table, report
from lqtrack.run.pipeline import load_job


def run(args: argparse.Namespace) -> int:
    out = output_dir(args.output)
    job = load_job(args.job) if args.job else None
    doc = report([Path(p) for p in args.logs], out, job=job, figures=not args.no_figures)
    print(format_table(list(doc["runs"].values())))
    for key, m in doc["runs"].items():
        if m.get("truncated"):
            print(f"{key}: the run was truncated ({m['truncated']}): the metrics cover only the "
                  f"{m['samples']} ticks before it")
    print(f"metrics: {out / 'metrics.json'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="metrics and figures of run logs",
                       description="Compute the tracking metrics of run logs (from "
                       "`lqtrack run`) against the job's reference; write DIR/metrics.json and "
                       "the figures (PNG) and print the metrics table.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="run logs <job>-<run>.log.csv")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    p.add_argument("--job", metavar="JOB",
                   help="the job file (default: the one named in each log's .run.json; logs "
                   "without one must be named <job>-<run>.log.csv)")
    p.add_argument("--no-figures", action="store_true", help="metrics only")
    p.set_defaults(func=run)
