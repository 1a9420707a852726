"""lqtrack.design(...): the design step from Python, numpy in and out."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.design.search import Design
from lqtrack.errors import InputError

_KEYS = ("run", "tolerance", "corner_tolerance", "u_max", "v_max", "a_max", "timing",
         "margin", "limits")


def design(job: Any, *, reference: Any = None, **requirements: Any) -> Design:
    """Design a job to a specification; returns a Design (numpy arrays t, r, y, deviation, u,
    rate; bandwidth; windows; q_windows, the Q(t) windows of per-corner tolerances; cycle0,
    cycle; rows = the specification table; runs = every designed run's Design in a multi-run
    job; job = the designed Job).

    job: a job file path, or the job as a dict of TOML tables ({"job": ..., "plant": ...,
    "run": [...]}). requirements: the [design] keys (tolerance, u_max, v_max, a_max, timing,
    margin, run), over those of the job's own [design]. reference: optional samples (N,) or
    (N, J) on the job's grid t_k = k T, instead of the job's [reference].
    """
    from lqtrack.design.search import design as run_design
    from lqtrack.job import jobs
    from lqtrack.model import references

    for key in requirements:
        if key not in _KEYS:
            raise InputError(f"design: unknown requirement {key!r}{jobs.did_you_mean(key, _KEYS)}"
                             f" (known: {', '.join(_KEYS)})")
    if isinstance(job, str | os.PathLike):
        path = Path(job)
        from lqtrack.run.pipeline import load_job

        data = jobs.tomllib.loads(load_job(path, design=False).path.read_text("utf-8-sig"))
    elif isinstance(job, dict):
        path, data = Path("<design>"), dict(job)
    else:
        raise InputError("design: job must be a job file path or a dict of TOML tables")
    spec = {**data.get("design", {}), **{k: _plain(v) for k, v in requirements.items()}}
    parsed = jobs.parse_job({**data, "design": spec}, path)
    ref = None
    if reference is not None:
        ref = references.samples(np.asarray(reference, dtype=np.float64), parsed.T)
    return run_design(parsed, ref)


def _plain(v: Any) -> Any:
    """numpy scalars and arrays as the TOML values the schema checks."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, dict):  # corner_tolerance {index: tolerance}: TOML's keys are strings
        return {str(k): _plain(x) for k, x in v.items()}
    return v
