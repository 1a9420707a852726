"""The identification experiment on the machine: an excitation reference under the job's P
servo (law "p", Kp from the run or [servo]), through the compiled controller against the
emulated machine (the job's [truth]), logged in memory. The tables are made in a temporary
directory: they are a means, not an output."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job, RunSpec
from lqtrack.model.references import Reference
from lqtrack.study.simulate import run_log, with_hardware
from lqtrack.tables import write_tables


def servo_run(job: Job) -> RunSpec:
    """The job's P servo: its first run of law "p", else one made from [servo]."""
    for run in job.runs:
        if run.law == "p":
            return run
    if job.servo is None:
        raise InputError(f"{job.path}: identification runs the P servo (44): give a [[run]] "
                         "with law = \"p\" or a [servo] bandwidth")
    return RunSpec(name="identify", law="p", title="identification", label="", Kp=None, Q=None,
                   P=None, S=None, method="discrete", horizon="infinite", blend=None,
                   feedforward="velocity_accel", hardware={})


def experiment(job: Job, run: RunSpec, reference: Reference, *, seed: int | None = None
               ) -> dict[str, np.ndarray]:
    """The log of `reference` tracked by the P servo on the machine; `seed` the card's noise
    seed (default: the job's)."""
    from lqtrack.job.plant_config import plant_model
    from lqtrack.solution.laws import build_tables

    if job.plant["kind"] != "hydraulic":
        raise InputError(f"{job.path}: identification fits the hydraulic joint (7)-(9); this "
                         f"plant is {job.plant['kind']!r}")
    tables = dataclasses.replace(build_tables(job, run, reference),
                                 plant_model=plant_model(job, run, axes=reference.J))
    spec = with_hardware(run, {"seed": seed}) if seed is not None else run
    with tempfile.TemporaryDirectory(prefix="lqtrack-identify-") as tmp:
        path = Path(tmp) / "excitation.lqt"
        write_tables(path, tables)
        log: dict[str, Any] = run_log(job, spec, path, axes=reference.J,
                                      duration=reference.N * job.T)
    return log
