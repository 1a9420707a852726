"""`lqtrack report LOG... -o DIR`: metrics.json, PNG figures, report.html and a table of the
metrics."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from lqtrack.commands import output_dir
from lqtrack.errors import InputError
from lqtrack.report.contour import CSV_CORNER_DEG
from lqtrack.report.rawlog import missing_line
from lqtrack.report.summary import format_table, report
from lqtrack.run.pipeline import load_job


def run(args: argparse.Namespace) -> int:
    out = output_dir(args.output)
    deg = args.corner_threshold
    if not (math.isfinite(deg) and 0.0 <= deg < 180.0):
        raise InputError(f"--corner-threshold {deg!r}: expected degrees in [0, 180)")
    job = load_job(args.job) if args.job else None
    doc = report([Path(p) for p in args.logs], out, job=job, figures=not args.no_figures,
                 html=not args.no_html, corner_threshold=deg)
    print(format_table(list(doc["runs"].values())))
    for key, m in doc["runs"].items():
        if m.get("truncated"):
            print(f"{key}: the run was truncated ({m['truncated']}): the metrics cover only the "
                  f"{m['samples']} ticks before it")
        if m.get("non_finite"):
            print(f"{key}: the log has a non-finite value ({m['non_finite']}): the metrics "
                  f"cover the {m['samples']} rows before it")
        if m.get("missing"):
            print(missing_line(key, m))
        line = corner_line(key, m)
        if line:
            print(line)
    print(f"metrics: {out / 'metrics.json'}")
    if not args.no_html:
        print(f"report: {out / 'report.html'}")
    return 0


def corner_line(key: str, m: dict) -> str | None:
    """The contour deviation at every corner of a multi-axis run, in the table's units."""
    corners = (m.get("contour_error") or {}).get("corners")
    if not corners:
        return None
    milli = m.get("unit") in ("rad", "m")
    unit = f"m{m['unit']}" if milli else (m.get("unit") or "output units")
    cells = [f"{i + 1} ({c['turn']:.0f}°) "
             + ("-" if c["deviation"] is None else f"{c['deviation'] * (1e3 if milli else 1):.3f}")
             for i, c in enumerate(corners)]
    return f"{key}: contour deviation per corner [{unit}]: " + ", ".join(cells)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="metrics, figures and report.html of run logs",
                       description="Compute the tracking metrics of run logs (from "
                       "`lqtrack run`, or written by lqtrack-controller directly) against the "
                       "job's reference; write DIR/metrics.json, the figures (PNG) and "
                       "DIR/report.html, and print the metrics table.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="run logs <job>-<run>.log.csv")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    p.add_argument("--job", metavar="JOB",
                   help="the job file (default: the one named in each log's .run.json; logs "
                   "without one must be named <job>-<run>.log.csv; without --job such a log "
                   "is measured alone)")
    p.add_argument("--no-figures", action="store_true", help="metrics only")
    p.add_argument("--no-html", action="store_true", help="no report.html")
    p.add_argument("--corner-threshold", metavar="DEG", type=float, default=CSV_CORNER_DEG,
                   help="a vertex of a CSV path (or of a log's reference) is a corner where "
                   f"the direction turns by more than DEG degrees (default {CSV_CORNER_DEG:g})")
    p.set_defaults(func=run)
