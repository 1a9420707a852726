"""The paper's two experiments end to end, into one folder (`lqtrack demo`): the job files
examples/tr400.toml and examples/arm.toml (installed into the package as lqtrack/examples/),
their tables, the controller runs, the metrics and the figures; `lqtrack demo ur5` the §5 path
on a UR5 (examples/ur5.toml), against the emulator and against MuJoCo (lqtrack.demo_mujoco)."""

from __future__ import annotations

import atexit
import contextlib
from importlib import resources
from pathlib import Path
from typing import Any

from lqtrack.job.jobs import Job
from lqtrack.report.summary import report
from lqtrack.run.pipeline import load_job, run

EXPERIMENTS = ("tr400", "arm")
# Not in "all": the 1 kHz estimator's study (examples/tr400_estimator.toml: 21 compiled runs,
# and 702 more on mismatched machines, in parallel).
ESTIMATOR = "estimator"
# Not in "all" either: §5 on a UR5 (examples/ur5.toml), which needs the `arms` extra.
ARMS = ("ur5",)
# a source tree (PYTHONPATH=offline_py) has no installed copy: examples/ of the repository
_SOURCE_EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def job_path(name: str) -> Path:
    """The shipped job file of experiment `name`, as a real file (job files name their CSV
    relative to themselves, and every message names the file)."""
    shipped = resources.files(__package__).joinpath("examples", f"{name}.toml")
    if not shipped.is_file():
        return _SOURCE_EXAMPLES / f"{name}.toml"
    if isinstance(shipped, Path):
        return shipped
    return _EXTRACTED.enter_context(resources.as_file(shipped))  # a zipped install


_EXTRACTED = contextlib.ExitStack()
atexit.register(_EXTRACTED.close)


def run_demo(experiment: str, out: Path) -> dict[str, Any]:
    """Generate, run and report `experiment` ("tr400", "arm", "ur5" or "all") into `out`;
    returns the metrics document plus the list of files written ("files")."""
    if experiment == ESTIMATOR:
        from lqtrack.report.estimator_study import study

        doc = study(load_job(job_path("tr400_estimator")), out)
        doc["files"] = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
        return doc
    if experiment in ARMS:
        doc = arm_demo(load_job(job_path(experiment)), out)
        doc["files"] = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
        return doc
    names = EXPERIMENTS if experiment == "all" else (experiment,)
    logs = []
    mismatch = None
    for name in names:
        job = load_job(job_path(name))
        logs += list(run(job, out).values())
        if name == "tr400":  # Fig. 7's experiment: the machine unlike the model
            from lqtrack.study import experiment

            mismatch = experiment.full_vs_simplified(job, out)
            experiment.write(job, out, mismatch)
    doc = report(logs, out)
    if mismatch is not None:
        doc["mismatch"] = mismatch["limits"]
    doc["files"] = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    return doc


def arm_demo(job: Job, out: Path) -> dict[str, Any]:
    """A URDF arm's job (examples/ur5.toml) generated, run on the emulator and reported, then
    its tables run against MuJoCo when it is installed (lqtrack.demo_mujoco): the metrics
    document with "mujoco", the comparison, or {"skipped": why}."""
    from lqtrack import demo_mujoco

    ran = run(job, out)
    doc = report(list(ran.values()), out)
    missing = demo_mujoco.mujoco_missing()
    doc["mujoco"] = ({"skipped": missing} if missing else
                     demo_mujoco.against_mujoco(job, ran, doc, out))
    return doc
