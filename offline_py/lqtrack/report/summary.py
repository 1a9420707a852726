"""Run logs -> metrics.json, PNG figures and a terminal table (`lqtrack report`, the demo).

Every metric compares the plant's true output (log column ytrue{j}) with the job's reference
(the un-blended path: for the two-step baseline the log's r{j} is the blended reference, but the
error that counts is the distance from the path the user asked for).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import __version__, files
from lqtrack.errors import InputError, with_context
from lqtrack.job.jobs import Job, RunSpec, servo_gain
from lqtrack.report import metrics
from lqtrack.run.pipeline import arm_initial_q, build_reference, job_for_log, job_inputs, run_meta


class _LazyPlots:
    """lqtrack.report.plots on first use: importing matplotlib costs about 1 s per CLI start."""

    def __getattr__(self, name: str) -> Any:
        from lqtrack.report import plots as module

        return getattr(module, name)


plots = _LazyPlots()

Log = Mapping[str, np.ndarray]


def _columns(log: Log, prefix: str, J: int) -> np.ndarray:
    try:
        return np.column_stack([np.asarray(log[f"{prefix}{j}"], float) for j in range(J)])
    except KeyError as exc:
        raise InputError(f"log has no column {exc.args[0]!r} (expected {J} axes)") from None


def motion_start(reference: Any) -> float:
    """Time at which the reference first moves (end of the initial dwell)."""
    for s in reference.segments:
        if s.kind != "dwell":
            return float(s.t_start)
    return float(reference.t0)


def run_metrics(job: Job, spec: RunSpec, reference: Any, log: Log) -> dict[str, Any]:
    """Every metric of one run (see lqtrack.report.metrics for the definitions)."""
    J = reference.J
    t = np.asarray(log["t"], float)
    N = min(len(t), reference.N)
    if N < 4:
        raise InputError(f"run {spec.name!r}: the log has {len(t)} rows, too few to measure")
    t = t[:N]
    r = np.asarray(reference.r, float).reshape(reference.N, J)[:N]
    if not np.allclose(t, reference.t[:N], rtol=0, atol=1e-9 * max(1.0, abs(t[-1]))):
        raise InputError(f"run {spec.name!r}: log times do not match the job's grid "
                         f"t0 + k T (T = {job.T} s)")
    y = _columns(log, "ytrue", J)[:N]
    u = _columns(log, "u", J)[:N]
    status = np.asarray(log["fault_code"])  # every row: a fault may come after the reference ends
    segs = [s for s in reference.segments if s.t_start < t[-1]]
    corners = [c for c in reference.corners if t[0] < c < t[-1]]
    ramps = metrics.ramp_errors(t, r, y, segs)
    cms = metrics.corner_metrics(t, r, y, corners, segs)
    out: dict[str, Any] = {
        "job": job.name, "job_hash": job.hash, "run_hash": job.run_hash(spec), "run": spec.name,
        "law": spec.law,
        "title": spec.title, "unit": job.unit, "u_unit": job.u_unit, "samples": int(N),
        "T": job.T, "faulted": bool(np.any(status != 0)),
        "truncated": getattr(log, "truncated", None),  # a signal ended the run early: why
        **metrics.error_stats(t, r, y, u),
    }
    moving = [m for m in ramps if np.linalg.norm(m["slope"]) > 0]
    if J == 1:
        out.update(metrics.summarize_ramps(ramps))
    else:
        out["ramp_error"] = (float(np.mean([np.linalg.norm(m["error"]) for m in moving]))
                             if moving else None)
    out["ramps"] = ramps
    out["corners"] = cms
    for key, name in (("deviation", "max_corner_deviation"), ("overshoot", "max_overshoot"),
                      ("oscillations", "max_oscillations")):
        out[name] = max((c[key] for c in cms), default=None)
    out["max_abs_asymmetry"] = max((abs(c["asymmetry"]) for c in cms), default=None)
    t_move = motion_start(reference)
    before = t < t_move - 1e-9
    out["t_motion"] = t_move
    out["peak_u_before_motion"] = float(np.abs(u[before]).max()) if before.any() else None
    if job.servo is not None or spec.Kp is not None:
        if job.plant["kind"] in ("hydraulic", "single_integrator") and moving:
            v = float(np.mean([abs(m["slope"][0]) for m in moving]))
            kkp = job.plant["K"] * servo_gain(job, spec)
            out["theory"] = {"ramp_error_P_45": v / kkp, "K_Kp": kkp, "rdot": v}
    if job.plant["kind"] == "two_link_arm":
        out.update(_task_space(job, reference, log, t, y, segs, corners, t_move, N))
    return out


def _task_space(job: Job, reference: Any, log: Log, t: np.ndarray, y: np.ndarray,
                segs: Sequence[Any], corners: Sequence[float], t_move: float,
                N: int) -> dict[str, Any]:
    contour = metrics.contour_metrics(t, y, reference.path_distance, segs, corners, t_move)
    out: dict[str, Any] = {"contour": contour}
    for kind in ("line", "arc"):
        vals = [c["interior_max"] for c in contour
                if c["kind"] == kind and c["interior_max"] is not None]
        out[f"contour_{kind}_interior_max"] = max(vals) if vals else None
        alls = [c["max"] for c in contour if c["kind"] == kind]
        out[f"contour_{kind}_max"] = max(alls) if alls else None
    taus = [np.asarray(log[f"tau{i}"], float)[:N] for i in range(2) if f"tau{i}" in log]
    out["peak_tau"] = float(np.abs(np.column_stack(taus)).max()) if taus else None
    return out


def run_figures(job: Job, spec: RunSpec, reference: Any, log: Log, out: Path) -> list[Path]:
    """The run's figures: Fig. 4-7 style for a joint, Fig. 2-3 style for task space."""
    base = f"{job.name}-{spec.name}"
    title = spec.title or f"{job.name}: {spec.name} ({spec.law})"
    corners = list(reference.corners)
    if job.plant["kind"] != "two_link_arm":
        scale, err_unit = _milli(job.unit)
        t, r, y = _aligned(reference, log)
        r_used = np.asarray(log["r0"], float)[: len(t)]
        return [plots.axis_run(out / f"{base}.png", t, r[:, 0], y[:, 0], title,
                               corners=corners, zoom_at=_first_reversal(reference),
                               r_used=None if np.array_equal(r_used, r[:, 0]) else r_used,
                               unit=job.unit, err_scale=scale, err_unit=err_unit)]
    sharp = _sharp_corner(reference)
    t, r, y = _aligned(reference, log)
    events = [("start of motion", motion_start(reference))]
    events += [("corner / stop", tc) for tc in reference.corners[1:]]
    events += [("tangent joint", s.t_start) for s in reference.segments if s.kind == "arc"]
    events += [("tangent joint", s.t_end) for s in reference.segments if s.kind == "arc"]
    r_used = _columns(log, "r", 2)[: len(t)]
    return [plots.xy_tracked(out / f"{base}-xy.png", r, y, t, corner=sharp, title=title,
                             contour=reference.path_distance(y), events=events,
                             bounds=[("1 mm", 1e-3), ("2 mm", 2e-3)],
                             inside=_inside(reference),
                             r_used=None if np.allclose(r_used, r, rtol=0, atol=1e-12)
                             else r_used),
            plots.controls(out / f"{base}-u.png", log, t_motion=motion_start(reference),
                           title=f"{title}: control variables u (task-space acceleration)",
                           unit=job.u_unit)]


def job_figures(job: Job, reference: Any, logs: Mapping[str, Log], out: Path) -> list[Path]:
    """Figures over all runs of a job: Fig. 1 (reference xy) for task space, the corner zoom
    (every law at the first reversal) for a joint."""
    if job.plant["kind"] == "two_link_arm":
        r = np.asarray(reference.r, float).reshape(reference.N, 2)
        marks: list[tuple[str, np.ndarray]] = [
            (f"start (at rest until t = {motion_start(reference):.1f} s)", r[0])]
        sharp = _sharp_corner(reference)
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
        return [plots.xy_reference(out / f"{job.name}-reference.png", r, labels=marks, arm=pose,
                                   title="Fig. 1: reference trajectory (xy-plot), "
                                   f"R = {job.reference['R']:g} m, ds/dt = "
                                   f"{job.reference['speed']:g} m/s")]
    apex = _first_reversal(reference)
    if apex is None or not logs:
        return []
    scale, err_unit = _milli(job.unit)
    outputs = {}
    for name, lg in logs.items():
        t, r, y = _aligned(reference, lg)
        outputs[job.run(name).label or name] = y[:, 0]
    return [plots.corner_zoom(out / f"{job.name}-corner.png", t, r[:, 0], outputs, apex,
                              unit=job.unit, err_scale=scale, err_unit=err_unit,
                              title=f"{job.name}: every law at the corner t = {apex:g} s")]


def _aligned(reference: Any, log: Log) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, the job's reference r (N, J) and the true output y (N, J) over the common samples."""
    J = reference.J
    N = min(len(log["t"]), reference.N)
    t = np.asarray(log["t"], float)[:N]
    r = np.asarray(reference.r, float).reshape(reference.N, J)[:N]
    return t, r, _columns(log, "ytrue", J)[:N]


def _milli(unit: str) -> tuple[float, str]:
    return (1e3, f"m{unit}") if unit in ("rad", "m") else (1.0, unit)


def _sharp_corner(reference: Any) -> np.ndarray | None:
    """The first corner where the path turns (a velocity jump between two moving segments)."""
    from lqtrack.solution.baseline import blend_events

    for _tc, pc, v1, v2 in blend_events(reference):
        if np.linalg.norm(v1) > 0 and np.linalg.norm(v2) > 0:
            return np.asarray(pc, float)
    return None


def _inside(reference: Any) -> np.ndarray | None:
    """Unit vector into the first sharp corner (bisecting the turn)."""
    from lqtrack.solution.baseline import blend_events

    for _tc, _pc, v1, v2 in blend_events(reference):
        n1, n2 = np.linalg.norm(v1), np.linalg.norm(v2)
        if n1 > 0 and n2 > 0:
            d = v2 / n2 - v1 / n1
            return d / np.linalg.norm(d)
    return None


def _first_reversal(reference: Any) -> float | None:
    from lqtrack.solution.baseline import blend_events

    for tc, _pc, v1, v2 in blend_events(reference):
        if float(np.dot(v1, v2)) < 0:
            return tc
    return None


_COLS = [("run", "{}", None), ("law", "{}", None), ("ramp err", "{:.3f}", "ramp_error"),
         ("ramp r'>0", "{:.3f}", "ramp_error_pos"), ("ramp r'<0", "{:.3f}", "ramp_error_neg"),
         ("corner dev", "{:.3f}", "max_corner_deviation"),
         ("overshoot", "{:.3f}", "max_overshoot"), ("|asym|", "{:.2f}", "max_abs_asymmetry"),
         ("osc", "{:.0f}", "max_oscillations"), ("rms err", "{:.3f}", "rms_error"),
         ("max err", "{:.3f}", "max_error"), ("peak |u|", "{:.3g}", "peak_u"),
         ("peak |du/dt|", "{:.3g}", "peak_du_dt"),
         ("contour line", "{:.3f}", "contour_line_interior_max"),
         ("contour arc", "{:.3f}", "contour_arc_interior_max")]
_MILLI = {"ramp_error", "ramp_error_pos", "ramp_error_neg", "max_corner_deviation",
          "max_overshoot", "rms_error", "max_error", "contour_line_interior_max",
          "contour_arc_interior_max"}


def format_table(runs: Sequence[Mapping[str, Any]]) -> str:
    """The terminal table: errors in milli-units of each job (mrad, mm); contour error away
    from corners and start (> 0.5 s)."""
    cols = [c for c in _COLS if c[2] is None or any(r.get(c[2]) is not None for r in runs)]
    rows = []
    for r in runs:
        row = []
        for _name, fmt, key in cols:
            if key is None:
                row.append(f"{r['job']}/{r['run']}" if _name == "run" else r["law"])
                continue
            v = r.get(key)
            if v is None:
                row.append("-")
            else:
                row.append(fmt.format(v * (1e3 if key in _MILLI and r["unit"] in ("rad", "m")
                                           else 1.0)))
        rows.append(row)
    units = sorted({f"m{r['unit']}" for r in runs if r["unit"] in ("rad", "m")})
    head = [c[0] for c in cols]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) if i > 1 else h.ljust(w)
                       for i, (h, w) in enumerate(zip(head, widths, strict=True)))]
    lines.append("  ".join("-" * w for w in widths))
    for row in rows:
        lines.append("  ".join(v.rjust(w) if i > 1 else v.ljust(w)
                               for i, (v, w) in enumerate(zip(row, widths, strict=True))))
    lines.append(f"errors in {', '.join(units) or 'output units'}; contour error away from "
                 "corners and start (> 0.5 s); |asym| = rounding asymmetry (0 symmetric, "
                 "1 cut late)")
    return "\n".join(lines)


def _run_grid(job: Job, spec: RunSpec, reference: Any, log: Log) -> tuple[Job, Any, Log]:
    """The run's own grid (lq_estimated runs at its estimator's rate): the job and reference it
    is measured on, and its log at the job's T for the figure of every law (every
    (job.T / T)-th row)."""
    from dataclasses import replace

    from lqtrack.job.jobs import control_period

    T = control_period(job, spec)
    if T == job.T:
        return job, reference, log
    rjob = replace(job, T=T)
    step = round(job.T / T)
    return rjob, build_reference(rjob), {c: np.asarray(v)[::step] for c, v in log.items()}


def report(logs: Sequence[Path], out: Path, *, job: Job | None = None,
           figures: bool = True) -> dict[str, Any]:
    """Metrics (and figures) of every log; writes out/metrics.json; returns its content.

    Every log (and its job) is read and measured before `out` is created, so a bad input
    leaves nothing behind. metrics.json has one entry per job and run: two logs of the same
    run are refused (which one counts would otherwise depend on the argument order).
    """
    from lqtrack.run.runner import read_log

    by_job: dict[str, tuple[Job, Any, dict[str, Log]]] = {}
    measured: list[tuple[Job, RunSpec, Any, Log, dict[str, Any]]] = []
    seen: dict[str, Path] = {}
    for path in logs:
        path = Path(path)
        log = read_log(path)  # the log itself first: a wrong file is named as such
        meta = run_meta(path, job)
        try:  # the job and run the log names: a refusal says which log led there
            jb = job_for_log(path, meta, job)
            spec = jb.run(meta["run"])
        except InputError as exc:
            raise with_context(exc, str(path)) from None
        key = f"{jb.name}/{spec.name}"
        if key in seen:
            raise InputError(f"{seen[key]} and {path}: both are logs of run {key}; expected "
                             "one log per run (give only the one to measure)")
        seen[key] = path
        if jb.hash not in by_job:
            by_job[jb.hash] = (jb, build_reference(jb), {})
        _, reference, lg = by_job[jb.hash]
        rjb, rref, log_on_job_grid = _run_grid(jb, spec, reference, log)
        try:
            _columns(log, "r", reference.J)  # the figures plot the reference used
            m = run_metrics(rjb, spec, rref, log)
        except InputError as exc:
            raise with_context(exc, str(path)) from None
        m["log"] = path.name
        m["fault"] = meta.get("fault")
        lg[spec.name] = log_on_job_grid
        measured.append((rjb, spec, rref, log, m))
    # metrics.json and the figures: staged, renamed together once all are written
    outs = files.OutputSet([p for path in logs for p in (path, Path(path).with_name(
        Path(path).name.removesuffix(".log.csv") + ".run.json"))])
    for jb, *_ in by_job.values():
        outs.add_inputs(job_inputs(jb))
    outs.add(out / "metrics.json", "metrics")
    with outs:
        outs.mkdir(out)
        job_figs: list[str] = []
        if figures:
            for jb, spec, reference, log, m in measured:
                m["figures"] = [p.name for p in run_figures(jb, spec, reference, log, out)]
            for jb, reference, lg in by_job.values():
                job_figs += [p.name for p in job_figures(jb, reference, lg, out)]
        results = [m for *_, m in measured]
        doc = {"tool": "lqtrack", "version": __version__, "figures": job_figs,
               "runs": {f"{m['job']}/{m['run']}": m for m in results}}
        outs.write_text(out / "metrics.json", json.dumps(doc, indent=1, allow_nan=False) + "\n",
                        "metrics")
    return doc
