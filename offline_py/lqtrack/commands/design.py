"""`lqtrack design JOB -o DIR`: the design step alone: writes DIR/<job>.designed.toml (the job
with the chosen weights and the time-scaled reference explicit) and prints the specification
table."""

from __future__ import annotations

import argparse

from lqtrack import files
from lqtrack.commands import output_dir
from lqtrack.commands.check import refuse
from lqtrack.errors import InputError
from lqtrack.job.feasibility import Infeasible


def run(args: argparse.Namespace) -> int:
    from lqtrack.design.search import design
    from lqtrack.design.table import format_spec
    from lqtrack.design.toml_out import designed_toml
    from lqtrack.run.pipeline import job_inputs, load_job

    out = output_dir(args.output)
    job = load_job(args.job, design=False)
    if job.design is None:
        raise InputError(f"{job.path}: [design]: required section missing (lqtrack design "
                         "designs a job to its [design] section: docs/job-format.md)")
    text = bytes(files.read_input(job.path, "job file", files.MAX_JOB_BYTES)).decode("utf-8-sig")
    try:
        d = design(job)
    except Infeasible as exc:
        return refuse("design", exc)
    target = out / f"{job.name}.designed.toml"
    outs = files.OutputSet(job_inputs(job))
    outs.add(target, "designed job")
    text = designed_toml(d, text)
    with outs:
        outs.mkdir(out)
        outs.write_text(target, text, "designed job")
    print(format_spec(d))
    print(f"designed job: {target}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("design", help="design a job to its [design] specification",
                       description="Choose the designed run's bandwidth from the tolerance and "
                       "slow the reference where a limit needs it (docs/job-format.md, "
                       "[design]); write DIR/<job>.designed.toml and print the specification "
                       "table. Exit 2 naming the binding tolerance or limit when it cannot be "
                       "met.")
    p.add_argument("job", metavar="JOB", help="job file (TOML) with a [design] section")
    p.add_argument("-o", "--output", metavar="DIR", required=True,
                   help="output directory (created if missing)")
    p.set_defaults(func=run)
