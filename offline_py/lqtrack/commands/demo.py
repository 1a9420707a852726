"""`lqtrack demo [tr400|arm|all] [-o DIR]`: the paper's two experiments end to end."""

from __future__ import annotations

import argparse

from lqtrack.commands import output_dir
from lqtrack.demo import EXPERIMENTS, run_demo
from lqtrack.report.summary import format_table


def run(args: argparse.Namespace) -> int:
    doc = run_demo(args.experiment, output_dir(args.output))
    print(format_table(list(doc["runs"].values())))
    print(f"{len(doc['files'])} files in {args.output}: tables (*.lqt), logs (*.log.csv), "
          "metrics.json, figures (*.png)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="reproduce the paper: TR400 saw-tooth and 2-link arm",
                       description="Generate, run on the compiled controller and report the "
                       "paper's experiments (§5 computed torque on a 2-link arm, §6 TR400 "
                       "saw-tooth) into one folder.")
    p.add_argument("experiment", nargs="?", default="all", choices=(*EXPERIMENTS, "all"),
                   help="which experiment (default: all)")
    p.add_argument("-o", "--output", metavar="DIR", default="lqtrack-demo",
                   help="output folder (default ./lqtrack-demo)")
    p.set_defaults(func=run)
