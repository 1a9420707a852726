"""`lqtrack check JOB`: every feasibility check of lqtrack.job.feasibility, writing nothing."""

from __future__ import annotations

import argparse
import sys

from lqtrack.job.feasibility import Infeasible, check, describe
from lqtrack.run.pipeline import load_job, run_names


def refuse(command: str, exc: Infeasible) -> int:
    """Print each refusal as its own error line (the CLI prints one per exception)."""
    for line in exc.lines:
        print(f"lqtrack {command}: error: {line}", file=sys.stderr)
    return exc.returncode


def warn(command: str, warnings: list[str]) -> None:
    for line in warnings:
        print(f"lqtrack {command}: warning: {line}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    job = load_job(args.job)
    try:
        reports, warnings = check(job, run_names(job, args.run),
                                  allow_saturation=args.allow_saturation, dtype=args.dtype)
    except Infeasible as exc:
        return refuse("check", exc)
    warn("check", warnings)
    for rep in reports:
        print(describe(job, rep))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="check a job's feasibility without writing anything",
                       description="Check every run of a job as `lqtrack generate` does before "
                       "it writes: computable numbers, the table size, the stability of the "
                       "sampled closed loop the runtime closes, and the predicted control "
                       "against every configured limit (docs/job-format.md). Writes nothing; "
                       "exit 2 with one line per refusal.")
    p.add_argument("job", metavar="JOB", help="job file (TOML)")
    p.add_argument("--run", action="append", metavar="NAME",
                   help="only this run (repeatable; default: every run)")
    p.add_argument("--allow-saturation", action="store_true",
                   help="a predicted control beyond a limit is a warning, not a refusal")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="table scalar type the size is computed for (default float64)")
    p.set_defaults(func=run)
