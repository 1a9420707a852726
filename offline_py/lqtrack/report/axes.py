"""The names of a job's axes in figures: the task-space coordinates a URDF arm's reference
moves (the two letters of plant.plane: an "xz" path is x, z), the joints q1..qn of a URDF arm
in joint space, else x, y, z by position for up to 3 axes and "axis j" beyond."""

from __future__ import annotations

from typing import Any


def axis_labels(job: Any, J: int | None = None) -> list[str]:
    """One name per axis of the job's reference (J axes; by default the reference's own). A
    URDF job is in joint space when it has one axis per joint: a task-space path needs
    plant.q0, one angle per joint (lqtrack.job.urdf_job)."""
    if J is None:
        from lqtrack.run.pipeline import build_reference

        J = build_reference(job).J
    pl = job.plant
    if pl["kind"] == "urdf":
        q0 = pl.get("q0")
        if q0 is None or J == len(q0):
            return [f"q{i + 1}" for i in range(J)]
        return list(pl["plane"])
    return ["x", "y", "z"][:J] if J <= 3 else [f"axis {j}" for j in range(J)]
