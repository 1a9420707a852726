"""A job's reference with its [time_scaling] applied (the reference a designed job runs)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from lqtrack.design.timescale import TimeMap, Window, fine_factor, scaled
from lqtrack.job.jobs import Job
from lqtrack.model.references import Reference


def fine_reference(job: Job, coarse: Reference) -> Reference:
    """The job's reference r0 sampled fine_factor(N) times finer than T, to the end of
    `coarse`: the scaled reference is read from it between its samples."""
    from lqtrack.run.pipeline import reference_as_given

    f = fine_factor(coarse.N)
    ref = dict(job.reference)
    if "t_end" in ref:  # the same end as the controller grid's, not the fine grid's own
        ref["t_end"] = coarse.t0 + (coarse.N - 1) * coarse.T
    return reference_as_given(replace(job, T=job.T / f, reference=ref, time_scaling=None))


def scaled_reference(job: Job, coarse: Reference, windows: Sequence[Window],
                     fine: Reference | None = None) -> tuple[Reference, TimeMap]:
    """`coarse` (the job's reference as given) slowed by `windows`."""
    if windows and fine is None:
        fine = fine_reference(job, coarse)
    return scaled(coarse, fine if fine is not None else coarse, windows)


def apply_time_scaling(job: Job, coarse: Reference) -> Reference:
    """The job's reference with its [time_scaling] windows, or `coarse` without them."""
    if not job.time_scaling:
        return coarse
    return scaled_reference(job, coarse, job.time_scaling["windows"])[0]
