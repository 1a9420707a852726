"""The names of a job's axes in figures: the task-space coordinates a URDF arm's reference
moves (x, y, z of the frame in the base, or the two letters of plant.plane), else x, y, z by
position for up to 3 axes and "axis j" beyond."""

from __future__ import annotations

from typing import Any


def axis_labels(job: Any, J: int | None = None) -> list[str]:
    """One name per axis of the job's reference (J axes; by default the reference's own)."""
    if J is None:
        from lqtrack.run.pipeline import build_reference

        J = build_reference(job).J
    if job.plant["kind"] == "urdf":
        from lqtrack.job.urdf_job import coordinate_names

        return coordinate_names(job, J)
    return ["x", "y", "z"][:J] if J <= 3 else [f"axis {j}" for j in range(J)]
