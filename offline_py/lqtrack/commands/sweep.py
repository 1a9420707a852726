"""`lqtrack sweep JOB -o DIR`: the job's laws on machines unlike their model, in parallel."""

from __future__ import annotations

import argparse
import json
import time

from lqtrack import files
from lqtrack.commands import output_dir
from lqtrack.errors import InputError
from lqtrack.run.pipeline import generate, load_job, run_names, stem


def run(args: argparse.Namespace) -> int:
    from lqtrack.study import sweep

    out = output_dir(args.output)
    job = load_job(args.job)
    section = job.sweep or {}  # the job's [sweep]; each flag given overrides its key
    if args.vary:
        vary = [sweep.parse_vary(v) for v in args.vary]
    elif "vary" in section:
        vary = [sweep.Vary(n, lo, hi) for n, (lo, hi) in section["vary"].items()]
    else:
        vary = list(sweep.DEFAULT_VARY)
    names = [v.name for v in vary]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputError(f"--vary {sorted(dup)[0]}: given twice")
    mode = args.mode or section.get("mode", "monte_carlo")
    samples = args.samples or section.get("samples", 1000)
    points = args.points or section.get("points", 7)
    seed = args.seed if args.seed is not None else section.get("seed", 1)
    runs = [r for r in run_names(job, args.run or section.get("runs")) if r.law != "lq"]
    if not runs:
        raise InputError(f"{job.path}: no run to sweep (laws with P feedback on the "
                               "measured position)")
    errors = sweep.design(vary, mode, points=points, samples=samples, seed=seed)
    outs = files.OutputSet([job.path])
    base = out / f"{job.name}.sweep"
    for suffix, what in ((".csv", "sweep table"), (".json", "sweep summary")):
        outs.add(f"{base}{suffix}", what)
    outs.add(out / f"{job.name}-sweep.png", "figure")
    tables, _warnings = generate(job, out, [r.name for r in runs])
    t0 = time.perf_counter()
    rows = sweep.sweep(job, runs, tables, vary, errors, workers=args.workers)
    wall = time.perf_counter() - t0
    summary = sweep.summarize(rows, vary, runs, mode=mode, seed=seed)
    summary["wall_seconds"] = wall
    summary["runs_per_second"] = len(rows) / wall
    with outs:
        outs.write_text(f"{base}.csv", sweep.to_csv(rows), "sweep table")
        outs.write_text(f"{base}.json", json.dumps(summary, indent=1) + "\n", "sweep summary")
        from lqtrack.study.sweep_plots import sweep_figure

        sweep_figure(out / f"{job.name}-sweep.png", rows, vary, [r.name for r in runs],
                     unit=job.unit, title=f"{job.name}: {len(errors)} machines ({mode})")
    print(sweep.format_summary(summary))
    print(f"{len(rows)} runs in {wall:.2f} s ({len(rows) / wall:.0f} runs/s); "
          f"{base}.csv, {base}.json, {job.name}-sweep.png; tables "
          + ", ".join(f"{stem(job, r)}.lqt" for r in runs))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="robustness: the laws on machines unlike their model",
                       description="Run each law of the job through the compiled controller on "
                       "emulated machines that differ from the tables' model (relative errors "
                       "of omega_h, zeta, K; dead time, friction, second resonance, valve "
                       "asymmetry as values), over a grid, one error at a time, or a seeded "
                       "Monte Carlo sample, in parallel (the job's [sweep] section gives the "
                       "defaults of these flags); writes DIR/<job>.sweep.csv (one row per "
                       "machine and law), DIR/<job>.sweep.json and DIR/<job>-sweep.png.")
    p.add_argument("job", metavar="JOB", help="job file (TOML); its [truth], if any, is the "
                   "machine the errors are applied to")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    p.add_argument("--vary", action="append", metavar="NAME=LO:HI",
                   help="an error and its range (repeatable; default: [sweep.vary], else "
                   "omega_h, zeta, K each -0.3:0.3 and dead_time=0:2)")
    p.add_argument("--mode", choices=("monte_carlo", "grid", "single"),
                   help="monte_carlo (default): --samples uniform draws; grid: every "
                   "combination of --points values; single: each error alone on its grid")
    p.add_argument("--samples", type=_positive_int, metavar="N",
                   help="Monte Carlo machines (default 1000)")
    p.add_argument("--points", type=_positive_int, metavar="N",
                   help="grid points per continuous error (default 7)")
    p.add_argument("--seed", type=int, help="Monte Carlo seed (default 1)")
    p.add_argument("--run", action="append", metavar="NAME", help="only this run (repeatable)")
    p.add_argument("--workers", type=_positive_int, metavar="N",
                   help="processes (default: the cores)")
    p.set_defaults(func=run)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 1")
    return n
