"""One run of a job's tables in this process: the compiled controller and the emulated machine
through the bindings (lqtrack._runtime.Hil), with the PLANT.toml text that `lqtrack run` would
write, the machine given by a [truth] of the caller's choice. The log comes back as arrays; no
file is written. Sweeps and identification run thousands of these."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import _runtime
from lqtrack.job.jobs import Job, RunSpec
from lqtrack.job.plant_config import plant_toml


def with_truth(job: Job, truth: Mapping[str, Any]) -> Job:
    """`job` with its [truth] replaced by `truth` (the tables do not change)."""
    return dataclasses.replace(job, truth=dict(truth))


def with_hardware(run: RunSpec, hardware: Mapping[str, Any]) -> RunSpec:
    """`run` with [run.hardware] overrides added (noise, seed, valve asymmetry)."""
    return dataclasses.replace(run, hardware={**run.hardware, **hardware})


def run_log(job: Job, run: RunSpec, tables: Path, *, axes: int = 1,
            duration: float | None = None) -> dict[str, np.ndarray]:
    """The log of `run` of `job` (its [truth] the machine) on the table file `tables`."""
    # lq senses the state; lq_estimated the outputs, fed back through the table's filter
    sense = {"lq": "state", "lq_estimated": "estimate"}.get(run.law, "outputs")
    text = plant_toml(job, run, axes=axes, sense=sense)
    hil = _runtime.Hil(tables, plant_text=text, name=f"{job.name}-{run.name}.plant.toml")
    return hil.run(duration=duration if duration is not None else job.duration)
