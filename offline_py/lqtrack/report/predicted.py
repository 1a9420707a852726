"""What a run is predicted to do, before anything runs (`lqtrack generate` prints it): corner
deviation or contour error, ramp error and peak |u| against the configured limits (a URDF
arm: each joint's peak torque and speed against its limits instead, lqtrack.job.urdf_limits),
measured with lqtrack.report.metrics on the predicted trajectory instead of a log.

The output is y* of lqtrack.report.prediction (the optimal trajectory (19) the tables hold, or
for the P laws the plant model closed by the law), measured as `lqtrack report` measures a
log; multi-axis runs get the contour error against the path's geometry (lqtrack.report.contour,
CSV paths as the polyline through their points). The control is the sampled law on the plant
model (lqtrack.job.feasibility.predicted_control), what the runtime will compute, so the peak
printed here is the one `lqtrack check` compares with the limits.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lqtrack.job.jobs import Job, RunSpec
from lqtrack.report import metrics
from lqtrack.tables import Tables

LIMIT_KEYS = ("valve_limit", "dac_limit", "output_limit", "torque_limit")


def predicted(job: Job, run: RunSpec, reference: Any, tables: Tables,
              joints: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The predicted figures of `run` (see the module doc), JSON-able. `joints`: a URDF arm's
    per-joint peaks where the limit check has evaluated them already
    (lqtrack.job.urdf_limits.UrdfWatch.joint_peaks), else evaluated here the same way."""
    from lqtrack.job.feasibility import arm_torques, predicted_control
    from lqtrack.report import contour
    from lqtrack.report.prediction import predicted as predicted_output
    from lqtrack.report.summary import geometric_path

    N, J = reference.N, reference.J
    x, u = predicted_control(job, run, tables)
    y, _u_opt, source = predicted_output(job, run, tables)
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
    out["contour"] = None
    if J > 1:  # the distance to the path's geometry (lqtrack.report.contour), per path corner
        res = contour.contour_error(geometric_path(job, reference), y)
        for c in res["corners"]:
            c["t"] = None if c["k"] is None else float(t[c["k"]])
        res["t_max"] = float(t[res["k_max"]])
        out["contour"] = res
    if tables.law == "urdf_torque":  # per joint, as `lqtrack check` evaluates the limits
        from lqtrack.job.urdf_limits import predicted_joints

        if joints is None:
            joints = predicted_joints(job, run, tables, x, u, n)
        out["peak"] = {"what": "tau", "joints": joints}
        return out
    if tables.law == "computed_torque":
        v, what, unit = arm_torques(job, tables, x, u), "tau", "N m"
    else:
        v, what, unit = u[:, :, 0], "u", job.u_unit
    a = np.abs(v[:n])
    k, j = np.unravel_index(int(np.argmax(a)), a.shape)
    hw = job.run_hardware(run)
    out["peak"] = {"what": what, "unit": unit, "value": float(a[k, j]), "t": float(t[k]),
                   "axis": int(j),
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
    """The lines `lqtrack generate` prints under a run's table file: multi-axis runs the
    contour error (max, and with `corners` per path corner), one axis the corner deviation."""
    parts = []
    cont = fig["contour"]
    if cont is not None:
        devs = [c["deviation"] for c in cont["corners"] if c["deviation"] is not None]
        parts.append(f"max contour error {_len(cont['max'], job.unit)} at t = "
                     f"{cont['t_max']:.3f} s")
        if devs:
            nc = len(cont["corners"])
            parts.append(f"max corner contour error {_len(max(devs), job.unit)} "
                         f"({nc} corner{'s' if nc != 1 else ''})")
    elif fig["corners"]:
        parts.append(f"max corner deviation {_len(fig['max_corner_deviation'], job.unit)} "
                     f"({len(fig['corners'])} corner{'s' if len(fig['corners']) != 1 else ''})")
    else:
        parts.append(f"max error {_len(fig['max_error'], job.unit)} (no corners)")
    parts.append(f"ramp error {_len(fig['ramp_error'], job.unit)}")
    pk = fig["peak"]
    if "joints" not in pk:
        lims = ", ".join(f"{key} = {lim:g}: {100.0 * pk['value'] / lim:.0f} %"
                         for key, lim in pk["limits"].items()) or "no limit configured"
        parts.append(f"peak |{pk['what']}| {pk['value']:.4g} {pk['unit']}".rstrip()
                     + f" at t = {pk['t']:.3f} s on {'joint' if pk['what'] == 'tau' else 'axis'} "
                     f"{pk['axis']} ({lims})")
    lines = [f"  predicted ({fig['source']}): " + ", ".join(parts)]
    if "joints" in pk:
        lines += _joint_lines(pk)
    return lines + (_corner_lines(job, fig) if corners else [])


def _joint_lines(pk: dict[str, Any]) -> list[str]:
    """A URDF arm's joints, one line each: the peak torque (a prismatic joint's force) and
    speed with their limits; the torques to 10 digits, to compare with an own evaluation."""
    lines = []
    for row in pk["joints"]:
        parts = []
        for sig, what, fmt in (("tau", "force" if row["prismatic"] else "torque", ".10g"),
                               ("qd", "speed", ".4g")):
            p = row[sig]
            lim = (f"{100.0 * p['value'] / p['limit']:.1f} % of {p['key']} {p['limit']:g} "
                   f"{p['unit']}" if math.isfinite(p["limit"]) else "no limit")
            parts.append(f"peak {what} {p['value']:{fmt}} {p['unit']} at t = {p['t']:.3f} s "
                         f"({lim})")
        lines.append(f"    joint {row['joint']}: " + ", ".join(parts))
    return lines


def _corner_lines(job: Job, fig: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    cont = fig["contour"]
    if cont is not None:
        for i, c in enumerate(cont["corners"]):
            at = ", ".join(f"{v:.6g}" for v in c["point"])
            dev = ("no sample near it" if c["deviation"] is None else
                   f"contour error {_len(c['deviation'], job.unit)} at t = {c['t']:.3f} s")
            lines.append(f"    corner {i} at ({at}), turn {c['turn']:.0f} deg: {dev}")
        return lines
    for i, c in enumerate(fig["corners"]):
        turn = f", turn {c['turn']:.0f} deg" if c["turn"] is not None else ""
        lines.append(f"    corner {i} at t = {c['t']:.3f} s{turn}: deviation "
                     f"{_len(c['deviation'], job.unit)}, overshoot "
                     f"{_len(c['overshoot'], job.unit)}")
    return lines
