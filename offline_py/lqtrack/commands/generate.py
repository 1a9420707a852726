"""`lqtrack generate JOB -o DIR`: one table file per [[run]] of the job, `DIR/<job>-<run>.lqt`."""

from __future__ import annotations

import argparse

from lqtrack.commands import output_dir
from lqtrack.commands.check import refuse, warn
from lqtrack.job.feasibility import Infeasible, check
from lqtrack.run.pipeline import generate, load_job, run_names

PREDICTED_MAX_BYTES = 32 << 20  # whole y* in memory: bounded, whatever the job


def run(args: argparse.Namespace) -> int:
    out = output_dir(args.output)
    job = load_job(args.job)
    # the checks of `lqtrack check` first: a refusal writes nothing; their tables are reused
    # the limits are checked on the blocks as they are written (one pass over the samples)
    try:
        reports, warnings = check(job, run_names(job, args.run),
                                  allow_saturation=args.allow_saturation, dtype=args.dtype,
                                  limits_later=True)
        written, sat = generate(job, out, args.run, dtype=args.dtype,
                                prebuilt={rep.run: rep.tables for rep in reports},
                                watches={rep.run: rep.watch for rep in reports},
                                allow_saturation=args.allow_saturation)
    except Infeasible as exc:
        return refuse("generate", exc)
    warn("generate", warnings + sat)
    from lqtrack.report.predicted import describe, predicted
    from lqtrack.run.pipeline import build_reference
    from lqtrack.tables import read_tables

    # The predicted figures need the whole y* at once: for tables up to PREDICTED_MAX_BYTES
    # (a long program's are streamed; `lqtrack report` measures its run).
    small = [name for name, path in written.items() if path.stat().st_size <= PREDICTED_MAX_BYTES]
    reference = build_reference(job) if small else None
    for name, path in written.items():
        print(f"{name}: {path}")
        if name not in small:
            print(f"  predicted: not printed for a table over {PREDICTED_MAX_BYTES >> 20} MB")
            continue
        run_spec = job.run(name)  # what the run is predicted to do, before it runs
        fig = predicted(job, run_spec, reference, read_tables(path))
        for line in describe(job, run_spec, fig, corners=args.corners):
            print(line)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("generate", help="solve a job off-line: one table file per run",
                       description="Solve the LQ tracking problems of a TOML job off-line and "
                       "write one table file per [[run]] into a directory, named "
                       "<job>-<run>.lqt (docs/job-format.md), and print per run what it is "
                       "predicted to do: corner deviation or contour error, ramp error, peak "
                       "|u| against the configured limits.")
    p.add_argument("job", metavar="JOB", help="job file (TOML)")
    p.add_argument("-o", "--output", metavar="DIR", required=True,
                   help="output directory (created if missing)")
    p.add_argument("--run", action="append", metavar="NAME",
                   help="only this run (repeatable; default: every run)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="table scalar type (default float64)")
    p.add_argument("--allow-saturation", action="store_true",
                   help="write the tables even where the predicted control exceeds a limit "
                   "(a warning on stderr instead of a refusal)")
    p.add_argument("--corners", action="store_true",
                   help="print the predicted deviation at every corner, not only the largest")
    p.set_defaults(func=run)
