"""`lqtrack generate JOB -o DIR`: one table file per [[run]] of the job, `DIR/<job>-<run>.lqt`."""

from __future__ import annotations

import argparse

from lqtrack.commands import output_dir
from lqtrack.commands.check import refuse, warn
from lqtrack.errors import InputError
from lqtrack.job.feasibility import Infeasible, check
from lqtrack.run.pipeline import generate, load_job, run_names

PREDICTED_MAX_BYTES = 32 << 20  # whole y* in memory: bounded, whatever the job


def _tolerance(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"expected a number 0 < TOL < 1, got {text!r}")
    return v


def run(args: argparse.Namespace) -> int:
    out = output_dir(args.output)
    job = load_job(args.job)
    # the checks of `lqtrack check` first: a refusal writes nothing; their tables are reused
    # the limits are checked on the blocks as they are written (one pass over the samples)
    preview = None
    if args.preview:
        from lqtrack.solution.preview import DEFAULT_TOL

        preview = DEFAULT_TOL if args.preview_tol is None else args.preview_tol
    elif args.preview_tol is not None:
        raise InputError("generate: --preview-tol needs --preview")
    try:
        reports, warnings = check(job, run_names(job, args.run),
                                  allow_saturation=args.allow_saturation, dtype=args.dtype,
                                  limits_later=True)
        written, sat = generate(job, out, args.run, dtype=args.dtype,
                                prebuilt={rep.run: rep.tables for rep in reports},
                                watches={rep.run: rep.watch for rep in reports},
                                allow_saturation=args.allow_saturation, preview=preview,
                                compact=args.compact)
    except Infeasible as exc:
        return refuse("generate", exc)
    warn("generate", warnings + sat)
    from lqtrack.report.predicted import describe, predicted
    from lqtrack.run.pipeline import build_reference
    from lqtrack.table_stream import TableSource, materialise

    # The predicted figures need the run's whole (full, not preview or compact) tables at once:
    # for tables up to PREDICTED_MAX_BYTES (a long program's are streamed; `lqtrack report`
    # measures its run).
    full = {rep.run: rep.tables for rep in reports
            if rep.tables is not None and (rep.table_bytes or 0) <= PREDICTED_MAX_BYTES}
    reference = build_reference(job) if full else None
    for name, path in written.items():
        print(f"{name}: {path}")
        if name not in full:
            print(f"  predicted: not printed for a table over {PREDICTED_MAX_BYTES >> 20} MB")
            continue
        run_spec = job.run(name)  # what the run is predicted to do, before it runs
        tables = full[name]
        if isinstance(tables, TableSource):
            tables = materialise(tables, job.chunk_samples)
        # a URDF arm's joint peaks: those the limit check just evaluated on the same run
        urdf = next((getattr(rep.watch, "urdf", None) for rep in reports if rep.run == name),
                    None)
        fig = predicted(job, run_spec, reference, tables,
                        joints=urdf.joint_peaks() if urdf is not None and urdf.peak else None)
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
    p.add_argument("--compact", action="store_true",
                   help="store only what the controller reads: gains once plus the segment "
                   "where they vary, u_ff, r and y_opt; no h, x_opt, u_opt (format 1.2)")
    p.add_argument("--preview", action="store_true",
                   help="write preview tables: constant gains and the kernel of the feedforward, "
                   "which the controller computes on line from the reference ahead "
                   "(docs/table-format.md, law preview)")
    p.add_argument("--preview-tol", type=_tolerance, metavar="TOL", default=None,
                   help="cut the kernel where ||(A_cl^T)^k|| < TOL (default 1e-13)")
    p.add_argument("--allow-saturation", action="store_true",
                   help="write the tables even where the predicted control exceeds a limit "
                   "(a warning on stderr instead of a refusal)")
    p.add_argument("--corners", action="store_true",
                   help="print the predicted deviation at every corner, not only the largest")
    p.set_defaults(func=run)
