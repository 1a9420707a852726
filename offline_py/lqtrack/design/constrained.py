"""[design] limits = "constrained": the bandwidth from the tolerance as with time scaling, then,
the timing kept, the constrained optimum |u| <= (1 - margin) u_max as the run's law (law 7,
lqtrack.solution.constrained). The designed job names it in a [constrained] section
(docs/job-format.md); its tables are that optimum, x*, u*, with the tracker's gains about it.

The tolerance is judged on the constrained trajectory and reported, not enforced: where the
limit binds, the constrained optimum is what the law can do with the timing kept, and the
specification table shows its deviation against the tolerance (over 100 % where the limit
costs accuracy)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lqtrack.design.search import (
    Design,
    _tolerance_refusal,
    bandwidth_range,
    cycle_time,
    predict,
    search,
    spec_rows,
)
from lqtrack.design.spec import read_spec
from lqtrack.design.timescale import TimeMap
from lqtrack.errors import InputError
from lqtrack.job import feasibility as fz
from lqtrack.job.jobs import Job
from lqtrack.model.references import Reference


def design_constrained(job: Job, reference: Reference | None = None) -> Design:
    """Design `job` (its [design] has limits = "constrained") on its own reference or on
    `reference`; raises fz.Infeasible when no stable bandwidth meets the tolerance even
    without the limit, InputError when the run or the limits are not the QP's."""
    from lqtrack.run.pipeline import reference_as_given
    from lqtrack.solution.constrained import constrained_tables, refuse_delay

    base = replace(job, time_scaling=None)
    coarse = reference if reference is not None else reference_as_given(base)
    spec = replace(read_spec(job, coarse.J), timing="keep")  # the timing is kept
    run = spec.run
    where = f"{job.path}: design.limits = 'constrained'"
    if run.law != "lq" or run.method != "discrete" or run.estimator is not None:
        raise InputError(f"{where}: run {run.name!r} has law {run.law!r}, method "
                         f"{run.method!r}: the constrained optimum needs law 'lq' with method "
                         "'discrete' and no [run.estimator]")
    try:
        refuse_delay(job, run)
    except InputError as exc:
        raise InputError(f"{where}: run {run.name!r}: {exc}") from None
    other = [lim.key for lim in spec.limits if lim.signal != "u"]
    if other:
        raise InputError(f"{where}: bounds the control u only; {', '.join(other)} "
                         f"{'needs' if len(other) == 1 else 'need'} limits = 'time_scaling' "
                         "(or remove it)")
    u_lims = [lim for lim in spec.limits if lim.signal == "u"]
    if not u_lims:
        raise InputError(f"{where}: no limit on u (give design.u_max or a hardware "
                         "valve_limit, dac_limit or output_limit)")
    held = np.asarray(u_lims[0].values[: coarse.J], dtype=np.float64) * (1.0 - spec.margin)
    lo, hi = bandwidth_range(job, spec)
    ok, best = search(job, spec, coarse, lo, hi)
    if ok is None:
        raise fz.Infeasible([_tolerance_refusal(job, spec, best, hi)])
    b = ok.b
    runs = tuple(spec.family.run(r, b) if r.name == run.name else r for r in job.runs)
    designed = replace(job, runs=runs, design=None,
                       constrained={"run": run.name, "u_max": held.tolist()})
    cand = designed.run(run.name)
    tables, c = constrained_tables(designed, cand, coarse, held)
    from lqtrack.job.plant_config import plant_model
    from lqtrack.tables import replace as replace_tables

    tables = replace_tables(tables, plant_model=plant_model(designed, cand, axes=coarse.J))
    p = predict(designed, spec, run, b, coarse, tables=tables)
    tm = TimeMap([], coarse.t0, coarse.t0 + (coarse.N - 1) * coarse.T, coarse.T)
    d = Design(job=designed, original=job, spec=spec, prediction=p, windows=[], timemap=tm,
               reference0=coarse, bound=hi, cycle0=cycle_time(coarse), cycle=cycle_time(coarse),
               constrained=c)
    d.rows = spec_rows(d)
    return d
