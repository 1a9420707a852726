"""The metrics of a log that `lqtrack-controller` wrote directly, without `lqtrack run`'s side
file and without a job: what the log alone supports, and which metrics it does not, and why.

The log holds the reference r the controller ran on (its table's), the true output ytrue and
the control u of every axis, and the fault columns. So the error statistics, peak |u| and
|du/dt|, the fault and (for 2 or more axes) the contour error against the polyline through the
logged reference samples are measured; what needs the job's reference geometry, its law or its
table is listed under "missing".
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.report import contour, metrics

FAULTS = {300: "sensor", 301: "dropout", 302: "watchdog", 303: "saturation",
          304: "end of tables", 305: "overrun", 306: "non-finite output"}  # docs/faults.md

MISSING = (
    ("ramp errors (45)", "the moving segments of the reference are in the job, not in the log"),
    ("corner deviation, overshoot, rounding asymmetry, oscillations",
     "the corner times and directions of the reference are in the job"),
    ("contour error per segment and on the un-blended path",
     "the geometric path is in the job; the log's reference is the table's (for the two-step "
     "baseline the blended one), so the contour error here is against that"),
    ("closed-loop poles and bandwidth", "the law and its gain are in the job and its table"),
    ("predicted y* and its errors", "the predicted trajectory is in the table"),
)


def side_file(log: Path) -> Path:
    return log.with_name(f"{log.name.removesuffix('.log.csv')}.run.json")


def is_raw(log: Path) -> bool:
    """A log without the side file `lqtrack run` writes beside it."""
    return not os.path.lexists(side_file(log))


def axes_of(log: Any) -> int:
    J = 0
    while f"r{J}" in log and f"ytrue{J}" in log and f"u{J}" in log:
        J += 1
    return J


def fault_of(log: Any) -> dict[str, Any] | None:
    """The first faulted row of a log: tick, t, fault code and name, reaction code."""
    codes = np.asarray(log["fault_code"])
    hit = np.flatnonzero(codes != 0)
    if not hit.size:
        return None
    k = int(hit[0])
    code = int(codes[k])
    return {"tick": int(log["tick"][k]), "t": float(log["t"][k]), "code": code,
            "name": FAULTS.get(code, "unknown"), "reaction": int(log["reaction"][k])}


def raw_metrics(path: Path, log: Any, *,
                threshold_deg: float = contour.CSV_CORNER_DEG) -> dict[str, Any]:
    """The metrics of one log read alone (see the module doc). JSON-able."""
    J = axes_of(log)
    if J == 0:
        raise InputError(f"{path}: the log has no columns r0, ytrue0 and u0 (expected a log of "
                         "lqtrack-controller with one output and one control per axis)")
    t = np.asarray(log["t"], float)
    if len(t) < 4:
        raise InputError(f"{path}: the log has {len(t)} rows, too few to measure")
    r = np.column_stack([np.asarray(log[f"r{j}"], float) for j in range(J)])
    y = np.column_stack([np.asarray(log[f"ytrue{j}"], float) for j in range(J)])
    u = np.column_stack([np.asarray(log[f"u{j}"], float) for j in range(J)])
    T = float(np.median(np.diff(t)))
    if not (math.isfinite(T) and T > 0):
        raise InputError(f"{path}: the times in column t do not increase")
    name = path.name.removesuffix(".log.csv")
    out: dict[str, Any] = {
        "job": None, "run": name, "law": None, "title": "", "unit": "", "u_unit": "",
        "samples": len(t), "T": T, "axes": J,
        "faulted": bool(np.any(np.asarray(log["fault_code"]) != 0)),
        "fault_log": fault_of(log), "fault": None,
        "truncated": getattr(log, "truncated", None), "log": path.name,
        "non_finite": getattr(log, "non_finite", None),
        "reference": "the log's own r (the table's reference)",
        **metrics.error_stats(t, r, y, u),
    }
    missing = list(MISSING)
    if J >= 2:
        moving = np.linalg.norm(np.diff(r, axis=0), axis=1) > 0
        if moving.any():
            path_r = contour.sampled_path(r, threshold_deg)
            res = contour.contour_error(path_r, y)
            for c in res["corners"]:
                c["t"] = None if c["k"] is None else float(t[c["k"]])
            res["t_max"] = float(t[res["k_max"]])
            devs = [c["deviation"] for c in res["corners"] if c["deviation"] is not None]
            out.update({"contour_error": res, "max_contour_error": res["max"],
                        "max_corner_contour": max(devs, default=None)})
    else:
        missing.append(("contour error", "one axis: there is no path in space to be off"))
    out["missing"] = [{"metrics": a, "why": b} for a, b in missing]
    return out


def missing_line(key: str, m: dict[str, Any]) -> str:
    """The terminal line saying what a log-only report leaves out."""
    why = "; ".join(f"{x['metrics']}: {x['why']}" for x in m["missing"])
    return (f"{key}: measured from the log alone (no {key}.run.json and no --job): not "
            f"measured: {why}")
