"""`lqtrack demo [tr400|arm|all] [-o DIR]`: the paper's two experiments end to end."""

from __future__ import annotations

import argparse

from lqtrack.commands import output_dir
from lqtrack.demo import ARMS, ESTIMATOR, EXPERIMENTS, run_demo
from lqtrack.report.summary import format_table


def run(args: argparse.Namespace) -> int:
    if args.experiment == "design":
        return _design(args)
    doc = run_demo(args.experiment, output_dir(args.output))
    if args.experiment == ESTIMATOR:
        print(f"{'run':<16} {'T [s]':>7} {'corner dev.':>12} {'ramp error':>11} {'RMS error':>10}")
        for name, m in doc["runs"].items():
            print(f"{name:<16} {m['T']:>7g} {m['max_corner_deviation']:>12.3e} "
                  f"{m['ramp_error']:>11.3e} {m['rms_error']:>10.3e}")
        from lqtrack.report.estimator_study import format_mismatch

        print(format_mismatch(doc))
        print(f"{len(doc['files'])} files in {args.output}: the study's metrics (*.json) and "
              "figures (*.png)")
        return 0
    mj = doc.get("mujoco")
    if mj is not None and "skipped" not in mj:
        from lqtrack.demo_mujoco import summary_lines, table_rows

        print(format_table(table_rows(doc, mj)))
        print("\n".join(summary_lines(mj)))
    else:
        print(format_table(list(doc["runs"].values())))
        if mj is not None:
            print(mj["skipped"])
    print(f"{len(doc['files'])} files in {args.output}: tables (*.lqt), logs (*.log.csv), "
          "metrics.json, figures (*.png)" + ("; the run against MuJoCo in mujoco/, both "
                                             "compared in README.md" if mj and "skipped" not in
                                             mj else ""))
    return 0


def _design(args: argparse.Namespace) -> int:
    """The design examples: each specification table and the files written."""
    from lqtrack.design.demo import run_design_demo

    for ex in run_design_demo(output_dir(args.output)):
        print(ex["table"])  # with the compiled run's worst deviation against the tolerance
        print("files: " + ", ".join(p.name for p in ex["files"]) + "\n")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="reproduce the paper: TR400 saw-tooth and 2-link arm",
                       description="Generate, run on the compiled controller and report the "
                       "paper's experiments (§5 computed torque on a 2-link arm, §6 TR400 "
                       "saw-tooth) into one folder.")
    p.add_argument("experiment", nargs="?", default="all",
                   choices=(*EXPERIMENTS, "all", "design", ESTIMATOR, *ARMS),
                   help="which experiment (default: all, the paper's two); design: the design "
                   "to a specification examples (docs/job-format.md, [design]); estimator: the "
                   "1 kHz estimator's study; ur5: §5 on a UR5 (the arms extra), against the "
                   "emulator and against MuJoCo (none of these is part of all)")
    p.add_argument("-o", "--output", metavar="DIR", default="lqtrack-demo",
                   help="output folder (default ./lqtrack-demo)")
    p.set_defaults(func=run)
