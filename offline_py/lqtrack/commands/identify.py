"""`lqtrack identify JOB -o DIR`: the hydraulic model (7)-(9) identified from closed-loop data
on the machine, and the job remade from it (DIR/<job>.identified.toml)."""

from __future__ import annotations

import argparse
import json
import tomllib

from lqtrack import files
from lqtrack.commands import output_dir
from lqtrack.errors import InputError
from lqtrack.job.jobs import parse_job
from lqtrack.run.pipeline import load_job


def run(args: argparse.Namespace) -> int:
    # scipy.optimize and scipy.signal on use only: every `lqtrack` start registers this command
    from lqtrack.study.identification import asjson, identified_job_text, identify
    from lqtrack.study.identify import parameter_table

    out = output_dir(args.output)
    job = load_job(args.job)
    if args.order is not None and args.model != "lti":
        raise InputError("--order: only with --model lti (the hydraulic model has 3 states)")
    outs = files.OutputSet([job.path])
    toml_path = outs.add(out / f"{job.name}.identified.toml", "identified job")
    report_path = outs.add(out / f"{job.name}.identify.json", "fit report")
    fig_path = outs.add(out / f"{job.name}-identify.png", "figure")
    if args.model == "lti":
        return _lti(args, job, outs, toml_path, report_path, fig_path)
    ident = identify(job, seconds=args.seconds, kind=args.excitation, seed=args.seed,
                     max_delay=args.max_delay)
    text = identified_job_text(job, ident)
    parse_job(tomllib.loads(text), toml_path)  # the new job must load: refuse it here if not
    with outs:
        outs.mkdir(out)
        outs.write_text(toml_path, text, "identified job")
        outs.write_text(report_path, json.dumps(asjson(ident), indent=1) + "\n", "fit report")
        from lqtrack.study.identify_plots import identify_figure

        identify_figure(fig_path, ident, unit=job.unit)
    f = ident.fit
    print("\n".join(parameter_table(f)))
    print(f"dead time {f.dead_time} ticks; fit {f.fit_percent:.2f} % (estimation), "
          f"{ident.validation_fit_percent:.2f} % (validation, fresh data)")
    print(f"{toml_path}, {report_path}, {fig_path}")
    return 0


def _lti(args: argparse.Namespace, job, outs, toml_path, report_path, fig_path) -> int:
    from lqtrack.study.identify_lti import identify_lti, lti_job_text
    from lqtrack.study.identify_plots import lti_figure

    if args.max_delay:
        raise InputError("--max-delay: only with --model hydraulic (an LTI model of higher "
                         "order takes a delay in its states)")
    f, _est, val = identify_lti(job, seconds=args.seconds, kind=args.excitation,
                                seed=args.seed, order=args.order)
    text = lti_job_text(job, f)
    parse_job(tomllib.loads(text), toml_path)  # the new job must load: refuse it here if not
    with outs:
        outs.mkdir(toml_path.parent)
        outs.write_text(toml_path, text, "identified job")
        outs.write_text(report_path, json.dumps(f.report(), indent=1) + "\n", "fit report")
        lti_figure(fig_path, f, val, unit=job.unit)
    print(f"order {f.order} (singular values "
          + ", ".join(f"{x:.3g}" for x in f.singular_values[:f.order + 2]) + " ...)")
    for r in f.report()["resonances"]:
        print(f"resonance omega {r['omega']:.5g} rad/s, zeta {r['zeta']:.4g}")
    print(f"fit {f.fit_percent:.2f} % (estimation), {f.validation_fit_percent:.2f} % "
          "(validation, fresh data)")
    print(f"{toml_path}, {report_path}, {fig_path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify", help="identify K, omega_h, zeta from closed-loop data",
                       description="Excite the joint under the job's P servo (PRBS or chirp "
                       "position reference within the valve limit and the stroke of the job's "
                       "reference) through the compiled controller against the emulated "
                       "machine, fit the exact ZOH model (7)-(9) by output error, validate on a "
                       "fresh experiment, and write DIR/<job>.identified.toml (the job with "
                       "[plant] replaced by the estimates), DIR/<job>.identify.json (the fit "
                       "report) and DIR/<job>-identify.png. --model lti: a general linear model "
                       "by subspace identification instead, written as [plant] kind = \"lti\" "
                       "with one law lq run.")
    p.add_argument("job", metavar="JOB", help="job file (TOML) with a hydraulic [plant]")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    p.add_argument("--excitation", choices=("prbs", "chirp"), default="prbs",
                   help="the reference (default prbs)")
    p.add_argument("--seconds", type=_seconds, default=20.0, metavar="S",
                   help="length of each experiment (default 20 s)")
    p.add_argument("--seed", type=int, default=1, help="PRBS seed (validation: seed + 1)")
    p.add_argument("--max-delay", type=int, choices=(0, 1, 2), default=0,
                   help="also fit a dead time of up to this many ticks (default 0)")
    p.add_argument("--model", choices=("hydraulic", "lti"), default="hydraulic",
                   help="hydraulic (default): K, omega_h, zeta of (7)-(9) by output error; "
                   "lti: a general linear model by subspace identification (PO-MOESP), "
                   "written as [plant] kind = \"lti\" with a law lq run")
    p.add_argument("--order", type=_order, metavar="N",
                   help="the lti model's order (default: chosen from the singular values)")
    p.set_defaults(func=run)


def _seconds(text: str) -> float:
    try:
        s = float(text)
    except ValueError:
        s = 0.0
    if not 2.0 <= s <= 3600.0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected seconds in [2, 3600]")
    return s


def _order(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 8:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an order in 1..8 (the lti "
                                         "plant's states)")
    return n
