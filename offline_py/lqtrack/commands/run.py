"""`lqtrack run JOB [--tables DIR] -o DIR`: each run of the job on the compiled controller
(`lqtrack-controller`, started as a process, against the emulated hardware of PLANT.toml)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from lqtrack.commands import output_dir
from lqtrack.run.pipeline import load_job
from lqtrack.run.pipeline import run as run_job


def seconds(text: str) -> float:
    """argparse type of --duration: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number of seconds > 0")
    return value


def realtime_line(name: str, report: dict[str, Any] | None) -> str:
    """One line of operator feedback per --realtime run: jitter and missed deadlines."""
    if not report:
        return f"{name}: realtime: no timing report from lqtrack-controller"
    return (f"{name}: realtime: {report.get('ticks')} ticks, jitter median "
            f"{1e3 * float(report.get('jitter_median_s', 0.0)):.3f} ms, max "
            f"{1e3 * float(report.get('jitter_max_s', 0.0)):.3f} ms, "
            f"{report.get('missed_deadlines')} missed deadlines")


def run(args: argparse.Namespace) -> int:
    out = output_dir(args.output)
    job = load_job(args.job)
    logs = run_job(job, out, tables_dir=Path(args.tables) if args.tables else None,
                   only=args.run, realtime=args.realtime, duration=args.duration,
                   on_realtime=lambda name, rep: print(realtime_line(f"{job.name}/{name}", rep),
                                                       flush=True),
                   allow_saturation=args.allow_saturation,
                   on_warning=lambda line: print(f"lqtrack run: warning: {line}",
                                                 file=sys.stderr))
    for name, path in logs.items():
        print(f"{name}: {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a job's tables on the compiled 100 Hz controller",
                       description="Write PLANT.toml for each run of the job and run "
                       "lqtrack-controller on its table file; logs go to "
                       "DIR/<job>-<run>.log.csv with a side file <job>-<run>.run.json for "
                       "`lqtrack report`.")
    p.add_argument("job", metavar="JOB", help="job file (TOML)")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    p.add_argument("--tables", metavar="DIR",
                   help="directory with the tables from `lqtrack generate` (default: generate "
                   "them into the output directory first)")
    p.add_argument("--run", action="append", metavar="NAME", help="only this run (repeatable)")
    p.add_argument("--realtime", action="store_true", help="pace the ticks at real time")
    p.add_argument("--allow-saturation", action="store_true",
                   help="when generating the tables: run even where the predicted control "
                   "exceeds a limit (a warning instead of a refusal, as for generate)")
    p.add_argument("--duration", type=seconds, metavar="S",
                   help="seconds of controller time (default: the table length)")
    p.set_defaults(func=run)
