"""Which figures a report draws, and from what (the drawing itself is lqtrack.report.plots).

Per run: a joint (one axis) gets the Fig. 4-7 style time plot with a zoom on its first reversal
(else its worst corner); a multi-axis run gets the xy figure (a projection on the first two
axes for 3 or more, and on axes 1-3 as well) with a zoom on the worst corner by contour
deviation, every axis over time, and the control variables. Per job: one comparison figure of
every law, at the first reversal or the worst corner (the whole run when the reference has no
corner), in the plane for a multi-axis job. The predicted y* (and u*) is dashed in each.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.job.jobs import Job, RunSpec
from lqtrack.report.axes import axis_labels
from lqtrack.run.pipeline import arm_initial_q


class _LazyPlots:
    """lqtrack.report.plots on first use: importing matplotlib costs about 1 s per CLI start."""

    def __getattr__(self, name: str) -> Any:
        from lqtrack.report import plots as module

        return getattr(module, name)


plots = _LazyPlots()


@dataclass
class RunView:
    """One measured run, as the figures need it."""

    job: Job
    spec: RunSpec
    reference: Any
    log: Any
    metrics: dict[str, Any]
    y_pred: np.ndarray | None = None  # (N, J) predicted output y*
    u_pred: np.ndarray | None = None  # (N, J) predicted control u*
    path: Any = None                  # lqtrack.report.contour.GeometricPath (J >= 2)


def columns(log: Any, prefix: str, J: int) -> np.ndarray:
    from lqtrack.report.summary import _columns

    return _columns(log, prefix, J)


def aligned(reference: Any, log: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, the job's reference r (N, J) and the true output y (N, J) over the common samples."""
    J = reference.J
    N = min(len(log["t"]), reference.N)
    t = np.asarray(log["t"], float)[:N]
    r = np.asarray(reference.r, float).reshape(reference.N, J)[:N]
    return t, r, columns(log, "ytrue", J)[:N]


def milli(unit: str) -> tuple[float, str]:
    return (1e3, f"m{unit}") if unit in ("rad", "m") else (1.0, unit)


def axis_names(J: int) -> list[str]:
    return ["x", "y", "z"][:J] if J <= 3 else [f"axis {j}" for j in range(J)]


def sharp_corner(reference: Any) -> np.ndarray | None:
    """The first corner where the path turns (a velocity jump between two moving segments)."""
    from lqtrack.solution.baseline import blend_events

    for _tc, pc, v1, v2 in blend_events(reference):
        if np.linalg.norm(v1) > 0 and np.linalg.norm(v2) > 0:
            return np.asarray(pc, float)
    return None


def inside(reference: Any) -> np.ndarray | None:
    """Unit vector into the first sharp corner (bisecting the turn)."""
    from lqtrack.solution.baseline import blend_events

    for _tc, _pc, v1, v2 in blend_events(reference):
        n1, n2 = np.linalg.norm(v1), np.linalg.norm(v2)
        if n1 > 0 and n2 > 0:
            d = v2 / n2 - v1 / n1
            return d / np.linalg.norm(d)
    return None


def first_reversal(reference: Any) -> float | None:
    from lqtrack.solution.baseline import blend_events

    for tc, _pc, v1, v2 in blend_events(reference):
        if float(np.dot(v1, v2)) < 0:
            return tc
    return None


def _worst_time_corner(views: Sequence[RunView]) -> float | None:
    """The corner time with the largest deviation |e| of any run."""
    best, tc = -1.0, None
    for v in views:
        for c in v.metrics.get("corners") or ():
            if c["deviation"] > best:
                best, tc = c["deviation"], c["t"]
    return tc


def _worst_path_corner(runs: Sequence[dict[str, Any]]) -> int | None:
    """The index of the path corner with the largest contour deviation of any run (metrics)."""
    best, idx = -1.0, None
    for m in runs:
        for i, c in enumerate((m.get("contour_error") or {}).get("corners", ())):
            if c["deviation"] is not None and c["deviation"] > best:
                best, idx = c["deviation"], i
    return idx


def _zoom(r: np.ndarray, dev: float) -> float:
    """Half-width of a corner zoom: 8 deviations, between 4 % and 25 % of the path extent."""
    extent = float(np.ptp(r, axis=0).max()) or 1.0
    return float(min(0.25 * extent, max(0.04 * extent, 8.0 * dev)))


def run_figures(v: RunView, out: Path) -> list[Path]:
    """The run's figures (see the module doc); their paths."""
    job, spec, reference, log = v.job, v.spec, v.reference, v.log
    base = f"{job.name}-{spec.name}"
    title = spec.title or f"{job.name}: {spec.name} ({spec.law})"
    corners = list(reference.corners)
    scale, err_unit = milli(job.unit)
    t, r, y = aligned(reference, log)
    N, J = len(t), reference.J
    yp = None if v.y_pred is None else v.y_pred[:N]
    r_used = columns(log, "r", J)[:N]
    blended = None if np.allclose(r_used, r, rtol=0, atol=1e-12) else r_used
    if J == 1:
        zoom_at = first_reversal(reference)
        if zoom_at is None:
            zoom_at = _worst_time_corner([v])
        return [plots.axis_run(out / f"{base}.png", t, r[:, 0], y[:, 0], title,
                               corners=corners, zoom_at=zoom_at,
                               r_used=None if blended is None else blended[:, 0],
                               unit=job.unit, err_scale=scale, err_unit=err_unit,
                               y_pred=None if yp is None else yp[:, 0])]
    from lqtrack.report.summary import motion_start

    arm = job.plant["kind"] == "two_link_arm"
    names = axis_labels(job, J)
    t_move = motion_start(reference)
    figs = []
    if arm:
        events = [("start of motion", t_move)]
        events += [("corner / stop", tc) for tc in reference.corners[1:]]
        events += [("tangent joint", s.t_start) for s in reference.segments if s.kind == "arc"]
        events += [("tangent joint", s.t_end) for s in reference.segments if s.kind == "arc"]
        figs.append(plots.xy_tracked(out / f"{base}-xy.png", r, y, t,
                                     corner=sharp_corner(reference), title=title,
                                     contour=v.path.distance(y), events=events,
                                     bounds=[("1 mm", 1e-3), ("2 mm", 2e-3)],
                                     inside=inside(reference), r_used=blended, y_pred=yp))
    else:
        k = _worst_path_corner([v.metrics])
        corner = cdir = None
        zoom = 0.1
        label = "the worst corner"
        if k is not None:
            c = v.path.corners[k]
            corner = c.point
            d = c.d_out - c.d_in
            cdir = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else None
            zoom = _zoom(r, v.metrics["contour_error"]["corners"][k]["deviation"])
            label = f"the worst corner (turn {c.turn:.0f}°)"
        events = [("start of motion", t_move)] + [("corner", tc) for tc in corners[1:]]
        dist = v.path.distance(y)
        planes = [(0, 1)] + ([(0, 2)] if J >= 3 else [])
        for a, b in planes:
            suffix = "-xy" if (a, b) == (0, 1) else f"-{axis_names(J)[a]}{axis_names(J)[b]}"
            proj = f" (projection on {names[a]}-{names[b]})" if J >= 3 else ""
            figs.append(plots.xy_tracked(
                out / f"{base}{suffix}.png", r[:, [a, b]], y[:, [a, b]], t,
                corner=None if corner is None else corner[[a, b]], zoom=zoom,
                title=title + proj, contour=dist, events=events,
                inside=None if cdir is None else cdir[[a, b]] / max(
                    np.linalg.norm(cdir[[a, b]]), 1e-300),
                r_used=None if blended is None else blended[:, [a, b]],
                y_pred=None if yp is None else yp[:, [a, b]],
                axis_labels=(f"{names[a]} [{job.unit}]", f"{names[b]} [{job.unit}]"),
                output="output y", scale=(scale, err_unit), zoom_label=label))
    figs.append(plots.axes_time(out / f"{base}-axes.png", t, r, y, y_pred=yp, names=names,
                                corners=corners, unit=job.unit, err_scale=scale,
                                err_unit=err_unit, title=f"{title}: every axis"))
    u_names = ["u_x", "u_y"] if arm else [f"u_{n}" if J <= 3 else f"u{j}"
                                          for j, n in enumerate(names)]
    figs.append(plots.controls(out / f"{base}-u.png", log, t_motion=t_move,
                               title=f"{title}: control variables u" +
                               (" (task-space acceleration)" if arm else ""),
                               unit=job.u_unit, names=u_names, u_pred=v.u_pred))
    return figs


def _reference_figure(job: Job, reference: Any, out: Path) -> Path:
    """Fig. 1: the arm's reference in the plane with its marked points and the arm's pose."""
    from lqtrack.report.summary import motion_start

    r = np.asarray(reference.r, float).reshape(reference.N, 2)
    marks: list[tuple[str, np.ndarray]] = [
        (f"start (at rest until t = {motion_start(reference):.1f} s)", r[0])]
    sharp = sharp_corner(reference)
    if sharp is not None:
        marks.append(("sharp corner", sharp))
    joints = [np.asarray(p) for s in reference.segments if s.kind == "arc"
              for p in (s.start, s.end)]
    if joints:
        marks.append(("tangent line-arc joints", np.array(joints).T))
    marks.append(("end (at rest)", r[-1]))
    q1, q2 = arm_initial_q(job, r[0])
    l1, l2 = job.plant["l1"], job.plant["l2"]
    elbow = np.array([l1 * np.cos(q1), l1 * np.sin(q1)])
    pose = np.array([[0.0, 0.0], elbow, elbow + l2 * np.array([np.cos(q1 + q2),
                                                                np.sin(q1 + q2)])])
    return plots.xy_reference(out / f"{job.name}-reference.png", r, labels=marks, arm=pose,
                              title="Fig. 1: reference trajectory (xy-plot), "
                              f"R = {job.reference['R']:g} m, ds/dt = "
                              f"{job.reference['speed']:g} m/s")


def job_figures(job: Job, reference: Any, views: Sequence[RunView], out: Path) -> list[Path]:
    """Figures over all runs of a job (see the module doc)."""
    figs = []
    if job.plant["kind"] == "two_link_arm":
        figs.append(_reference_figure(job, reference, out))
    if not views:
        return figs
    scale, err_unit = milli(job.unit)
    label = {v.spec.name: v.spec.label or v.spec.name for v in views}
    outputs, predicted, contours = {}, {}, {}
    t = r = None
    for v in views:
        tv, rv, y = aligned(reference, v.log)
        if t is None or len(tv) > len(t):
            t, r = tv, rv
        outputs[label[v.spec.name]] = y
        if v.y_pred is not None:
            predicted[label[v.spec.name]] = v.y_pred[: len(tv)]
        if v.path is not None:
            contours[label[v.spec.name]] = v.path.distance(y)
    n = min(len(y) for y in outputs.values())
    t, r = t[:n], r[:n]
    outputs = {k: y[:n] for k, y in outputs.items()}
    predicted = {k: y[:n] for k, y in predicted.items()}
    if reference.J == 1:
        tc = first_reversal(reference)
        if tc is None:
            tc = _worst_time_corner(views)
        if tc is not None:
            return [*figs, plots.corner_zoom(
                out / f"{job.name}-corner.png",
                t,
                r[:, 0],
                {k: y[:, 0] for k, y in outputs.items()},
                tc,
                unit=job.unit,
                err_scale=scale,
                err_unit=err_unit,
                predicted={k: y[:, 0] for k, y in predicted.items()},
                title=f"{job.name}: every law at the corner t = {tc:g} s")]
        mid, half = 0.5 * (t[0] + t[-1]), 0.5 * (t[-1] - t[0]) + job.T
        return [*figs, plots.corner_zoom(
            out / f"{job.name}-compare.png",
            t,
            r[:, 0],
            {k: y[:, 0] for k, y in outputs.items()},
            mid,
            half_width=half,
            unit=job.unit,
            err_scale=scale,
            err_unit=err_unit,
            predicted={k: y[:, 0] for k, y in predicted.items()},
            xlabel=f"time from the middle of the run, t = {mid:g} s [s]",
            title=f"{job.name}: every law over the whole run (the reference has no corner)")]
    k = _worst_path_corner([v.metrics for v in views])
    corner, zoom = None, 0.1
    if k is not None:
        path = next(v.path for v in views if v.path is not None)
        corner = path.corners[k].point[:2]
        dev = max(v.metrics["contour_error"]["corners"][k]["deviation"] or 0.0 for v in views)
        zoom = _zoom(r[:, :2], dev)
    names = axis_labels(job, reference.J)
    proj = f" (projection on {names[0]}-{names[1]})" if reference.J >= 3 else ""
    return [*figs, plots.xy_compare(
        out / f"{job.name}-compare-xy.png",
        r[:, :2],
        t,
        {k2: y[:, :2] for k2, y in outputs.items()},
        contours,
        predicted={k2: y[:, :2] for k2, y in predicted.items()},
        corner=corner,
        zoom=zoom,
        axes=(f"{names[0]} [{job.unit}]", f"{names[1]} [{job.unit}]"),
        scale=(scale, err_unit),
        title=f"{job.name}: every law{proj}")]


def raw_figures(base: str, log: Any, m: dict[str, Any], out: Path,
                threshold_deg: float) -> list[Path]:
    """The figures of a log read without its job (lqtrack.report.rawlog): every axis over
    time, the plane for 2 or more axes (against the polyline of the logged reference) and the
    controls. No predicted y*: that is in the table, which such a log does not name."""
    from lqtrack.report import contour

    J = m["axes"]
    t = np.asarray(log["t"], float)
    r, y = columns(log, "r", J), columns(log, "ytrue", J)
    names = axis_names(J)
    figs = []
    if "contour_error" in m:
        path = contour.sampled_path(r, threshold_deg)
        k = _worst_path_corner([m])
        corner = None if k is None else path.corners[k].point[:2]
        dev = 0.0 if k is None else m["contour_error"]["corners"][k]["deviation"]
        figs.append(plots.xy_tracked(
            out / f"{base}-xy.png", r[:, :2], y[:, :2], t, corner=corner,
            zoom=_zoom(r[:, :2], dev), title=f"{base} (from the log alone)",
            contour=path.distance(y), axis_labels=(names[0], names[1]), output="output y",
            scale=(1.0, "output units"), zoom_label="the worst corner"))
    figs.append(plots.axes_time(out / f"{base}-axes.png", t, r, y, names=names, unit="-",
                                err_scale=1.0, err_unit="output units",
                                title=f"{base}: every axis (from the log alone)"))
    figs.append(plots.controls(out / f"{base}-u.png", log, title=f"{base}: control u",
                               unit="-", names=[f"u{j}" for j in range(J)]))
    return figs
