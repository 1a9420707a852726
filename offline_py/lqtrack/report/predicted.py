"""What a run is predicted to do, before anything runs (`lqtrack generate` prints it): corner
deviation or contour error, ramp error and peak |u| against the configured limits, measured
with lqtrack.report.metrics on the predicted trajectory instead of a log.

The trajectory is the optimal one (19) the tables hold (x_opt, y_opt) where they have it; for
the P laws, whose tables hold none, it is the sampled law on the plant model
(lqtrack.job.feasibility.predicted_control, the same prediction the limit check uses). The
control is always that sampled prediction, what the runtime will compute, so the peak printed
here is the one `lqtrack check` compares with the limits.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job, RunSpec
from lqtrack.report import metrics
from lqtrack.tables import Tables

LIMIT_KEYS = ("valve_limit", "dac_limit", "output_limit", "torque_limit")


def predicted(job: Job, run: RunSpec, reference: Any, tables: Tables) -> dict[str, Any]:
    """The predicted figures of `run` (see the module doc), JSON-able."""
    from lqtrack.job.feasibility import arm_torques, predicted_control
    from lqtrack.solution.laws import model_plant

    N, J = reference.N, reference.J
    x, u = predicted_control(job, run, tables)
    if tables.y_opt is not None:
        y, source = np.asarray(tables.y_opt, float).reshape(tables.N, J), "optimal trajectory (19)"
    else:
        D = model_plant(job).D
        y = np.einsum("pn,kjn->kj", D[:1], x)
        source = "sampled law on the plant model"
    n = min(N, tables.N)
    if job.duration is not None:  # the runtime runs job.duration, not the whole table
        n = max(2, min(n, math.floor(job.duration / job.T + 1e-9)))
    t = reference.t[:n]
    r = np.asarray(reference.r, float).reshape(N, J)[:n]
    y = y[:n]
    segs = [s for s in reference.segments if s.t_start < t[-1]]
    corners = [c for c in reference.corners if t[0] < c < t[-1]]
    ramps = metrics.ramp_errors(t, r, y, segs)
    moving = [m for m in ramps if np.linalg.norm(m["slope"]) > 0]
    out: dict[str, Any] = {"source": source, "samples": int(n),
                           "max_error": float(np.linalg.norm(r - y, axis=1).max()),
                           "corners": metrics.corner_metrics(t, r, y, corners, segs)}
    out["max_corner_deviation"] = max((c["deviation"] for c in out["corners"]), default=None)
    if J == 1:
        out["ramp_error"] = metrics.summarize_ramps(ramps)["ramp_error"]
    else:
        out["ramp_error"] = (float(np.mean([np.linalg.norm(m["error"]) for m in moving]))
                             if moving else None)
    out["contour_max"] = None
    if J > 1:
        try:
            out["contour_max"] = float(np.max(reference.path_distance(y)))
        except InputError:  # a reference without a geometric path (samples)
            pass
    if tables.law == "computed_torque":
        v, what, unit = arm_torques(job, tables, x, u), "tau", "N m"
    else:
        v, what, unit = u[:, :, 0], "u", job.u_unit
    a = np.abs(v[:n])
    k, j = np.unravel_index(int(np.argmax(a)), a.shape)
    hw = job.run_hardware(run)
    out["peak"] = {"what": what, "unit": unit, "value": float(a[k, j]),
                   "t": float(t[min(k, n - 1)]), "axis": int(j),
                   "limits": {key: float(hw[key]) for key in LIMIT_KEYS
                              if hw.get(key) is not None
                              and (key != "torque_limit") == (what == "u")}}
    return out


def _len(x: float | None, unit: str) -> str:
    if x is None:
        return "n/a"
    if unit in ("m", "rad"):
        return f"{x * 1e3:.4g} m{unit}"
    return f"{x:.4g} {unit}".rstrip()


def describe(job: Job, run: RunSpec, fig: dict[str, Any], corners: bool = False) -> list[str]:
    """The lines `lqtrack generate` prints under a run's table file."""
    parts = []
    if fig["contour_max"] is not None:
        parts.append(f"max contour error {_len(fig['contour_max'], job.unit)}")
    if fig["corners"]:
        parts.append(f"max corner deviation {_len(fig['max_corner_deviation'], job.unit)} "
                     f"({len(fig['corners'])} corner{'s' if len(fig['corners']) != 1 else ''})")
    elif fig["contour_max"] is None:
        parts.append(f"max error {_len(fig['max_error'], job.unit)} (no corners)")
    parts.append(f"ramp error {_len(fig['ramp_error'], job.unit)}")
    pk = fig["peak"]
    lims = ", ".join(f"{key} = {lim:g}: {100.0 * pk['value'] / lim:.0f} %"
                     for key, lim in pk["limits"].items()) or "no limit configured"
    parts.append(f"peak |{pk['what']}| {pk['value']:.4g} {pk['unit']}".rstrip()
                 + f" at t = {pk['t']:.3f} s on {'joint' if pk['what'] == 'tau' else 'axis'} "
                 f"{pk['axis']} ({lims})")
    lines = [f"  predicted ({fig['source']}): " + ", ".join(parts)]
    if corners:
        for i, c in enumerate(fig["corners"]):
            turn = f", turn {c['turn']:.0f} deg" if c["turn"] is not None else ""
            lines.append(f"    corner {i} at t = {c['t']:.3f} s{turn}: deviation "
                         f"{_len(c['deviation'], job.unit)}, overshoot "
                         f"{_len(c['overshoot'], job.unit)}")
    return lines
