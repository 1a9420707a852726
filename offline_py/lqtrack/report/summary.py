"""Run logs -> metrics.json, PNG figures and a terminal table (`lqtrack report`, the demo).

Every metric compares the plant's true output (log column ytrue{j}) with the job's reference
(the un-blended path: for the two-step baseline the log's r{j} is the blended reference, but the
error that counts is the distance from the path the user asked for).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import __version__, files
from lqtrack.errors import InputError, with_context
from lqtrack.job.jobs import Job, RunSpec, servo_gain
from lqtrack.model import references
from lqtrack.report import contour, metrics
from lqtrack.report.figures import RunView, job_figures, run_figures
from lqtrack.run.pipeline import build_reference, job_for_log, job_inputs, run_meta
from lqtrack.tables import json_default

Log = Mapping[str, np.ndarray]


def _columns(log: Log, prefix: str, J: int) -> np.ndarray:
    try:
        return np.column_stack([np.asarray(log[f"{prefix}{j}"], float) for j in range(J)])
    except KeyError as exc:
        raise InputError(f"log has no column {exc.args[0]!r} (expected {J} axes)") from None


def motion_start(reference: Any) -> float:
    """Time at which the reference first moves (end of the initial dwell); for a reference
    without segments (CSV, samples) the last sample still equal to the first."""
    for s in reference.segments:
        if s.kind != "dwell":
            return float(s.t_start)
    if not reference.segments:
        r = np.asarray(reference.r, float).reshape(reference.N, -1)
        moved = np.flatnonzero(np.any(r != r[0], axis=1))
        if moved.size:
            return float(reference.t[max(int(moved[0]) - 1, 0)])
    return float(reference.t0)


def geometric_path(job: Job, reference: Any,
                   threshold_deg: float = contour.CSV_CORNER_DEG) -> contour.GeometricPath:
    """The path the contour error is measured against: a CSV reference's own points (not the
    resampled ones), else the reference's segments (lqtrack.report.contour.path_of)."""
    points = None
    csv = job.csv_path()
    if csv is not None:
        points = references.read_csv_points(csv)[:, 1:]
    return contour.path_of(reference, points=points, threshold_deg=threshold_deg)


def run_metrics(job: Job, spec: RunSpec, reference: Any, log: Log, *,
                path: contour.GeometricPath | None = None,
                predicted: tuple[np.ndarray, str] | None = None) -> dict[str, Any]:
    """Every metric of one run (see lqtrack.report.metrics and lqtrack.report.contour for the
    definitions). `path`: the geometric path (J >= 2; default geometric_path); `predicted`:
    the predicted output y* (N, J) and what it is, measured like the output."""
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
        "non_finite": getattr(log, "non_finite", None),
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
    if J >= 2:
        if path is None:
            path = geometric_path(job, reference)
        out.update(_contour(path, t, y, segs, corners, t_move))
    if predicted is not None:
        out["predicted"] = _predicted(predicted, t, r, y, path)
    if job.plant["kind"] == "two_link_arm":
        out.update(_task_space(log, N))
    return out


def _contour(path: contour.GeometricPath, t: np.ndarray, y: np.ndarray, segs: Sequence[Any],
             corners: Sequence[float], t_move: float) -> dict[str, Any]:
    """The contour error of a multi-axis run: over the whole run and per path corner
    (lqtrack.report.contour), and per segment of a polyline or line-arc reference."""
    res = contour.contour_error(path, y)
    for c in res["corners"]:
        c["t"] = None if c["k"] is None else float(t[c["k"]])
    res["t_max"] = float(t[res["k_max"]])
    devs = [c["deviation"] for c in res["corners"] if c["deviation"] is not None]
    geo = [s for s in segs if s.kind in ("line", "arc", "dwell")]
    per_seg = metrics.contour_metrics(t, y, path.distance, geo, corners, t_move) if geo else []
    out: dict[str, Any] = {"contour_error": res, "max_contour_error": res["max"],
                           "max_corner_contour": max(devs, default=None), "contour": per_seg}
    for kind in ("line", "arc"):
        vals = [c["interior_max"] for c in per_seg
                if c["kind"] == kind and c["interior_max"] is not None]
        out[f"contour_{kind}_interior_max"] = max(vals) if vals else None
        alls = [c["max"] for c in per_seg if c["kind"] == kind]
        out[f"contour_{kind}_max"] = max(alls) if alls else None
    return out


def _predicted(predicted: tuple[np.ndarray, str], t: np.ndarray, r: np.ndarray,
               y: np.ndarray, path: contour.GeometricPath | None) -> dict[str, Any]:
    """The predicted y* measured as the output is, and how far the output ran from it."""
    yp, what = predicted
    N = len(t)
    yp = np.asarray(yp, float).reshape(len(yp), -1)[:N]
    e = np.linalg.norm(r[: len(yp)] - yp, axis=1)
    out: dict[str, Any] = {"source": what, "rms_error": float(np.sqrt(np.mean(e ** 2))),
                           "max_error": float(e.max()),
                           "max_output_minus_predicted": float(
                               np.linalg.norm(y[: len(yp)] - yp, axis=1).max())}
    if path is not None:
        pc = contour.contour_error(path, yp)
        out["contour_max"] = pc["max"]
        out["corner_contour"] = [c["deviation"] for c in pc["corners"]]
    return out


def _task_space(log: Log, N: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    taus = [np.asarray(log[f"tau{i}"], float)[:N] for i in range(2) if f"tau{i}" in log]
    out["peak_tau"] = float(np.abs(np.column_stack(taus)).max()) if taus else None
    return out


_COLS = [("run", "{}", None), ("law", "{}", None), ("ramp err", "{:.3f}", "ramp_error"),
         ("ramp r'>0", "{:.3f}", "ramp_error_pos"), ("ramp r'<0", "{:.3f}", "ramp_error_neg"),
         ("corner dev", "{:.3f}", "max_corner_deviation"),
         ("overshoot", "{:.3f}", "max_overshoot"), ("|asym|", "{:.2f}", "max_abs_asymmetry"),
         ("osc", "{:.0f}", "max_oscillations"), ("rms err", "{:.3f}", "rms_error"),
         ("max err", "{:.3f}", "max_error"), ("peak |u|", "{:.3g}", "peak_u"),
         ("peak |du/dt|", "{:.3g}", "peak_du_dt"),
         ("contour line", "{:.3f}", "contour_line_interior_max"),
         ("contour arc", "{:.3f}", "contour_arc_interior_max"),
         ("contour max", "{:.3f}", "max_contour_error"),
         ("corner contour", "{:.3f}", "max_corner_contour"),
         ("y* contour", "{:.3f}", "predicted_contour_max"),
         ("bw [Hz]", "{:.3g}", "bandwidth_hz")]
_MILLI = {"ramp_error", "ramp_error_pos", "ramp_error_neg", "max_corner_deviation",
          "max_overshoot", "rms_error", "max_error", "contour_line_interior_max",
          "contour_arc_interior_max", "max_contour_error", "max_corner_contour",
          "predicted_contour_max"}


def table_cells(runs: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """The metrics table's head and rows as text (errors in milli-units of each job), for the
    terminal and report.html; a column no run has is left out."""
    def value(r: Mapping[str, Any], key: str) -> Any:
        if key == "predicted_contour_max":
            return (r.get("predicted") or {}).get("contour_max")
        return r.get(key)

    cols = [c for c in _COLS if c[2] is None or any(value(r, c[2]) is not None for r in runs)]
    rows = []
    for r in runs:
        row = []
        for _name, fmt, key in cols:
            if key is None:
                name = r["run"] if r["job"] is None else f"{r['job']}/{r['run']}"
                row.append(name if _name == "run" else (r["law"] or "-"))
                continue
            v = value(r, key)
            if v is None:
                row.append("-")
            else:
                row.append(fmt.format(v * (1e3 if key in _MILLI and r["unit"] in ("rad", "m")
                                           else 1.0)))
        rows.append(row)
    return [c[0] for c in cols], rows


def format_table(runs: Sequence[Mapping[str, Any]]) -> str:
    """The terminal table: errors in milli-units of each job (mrad, mm); contour error away
    from corners and start (> 0.5 s) per segment kind, and over the whole run and at the
    corners for every multi-axis run; bw the closed-loop bandwidth."""
    head, rows = table_cells(runs)
    units = sorted({f"m{r['unit']}" for r in runs if r["unit"] in ("rad", "m")})
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) if i > 1 else h.ljust(w)
                       for i, (h, w) in enumerate(zip(head, widths, strict=True)))]
    lines.append("  ".join("-" * w for w in widths))
    for row in rows:
        lines.append("  ".join(v.rjust(w) if i > 1 else v.ljust(w)
                               for i, (v, w) in enumerate(zip(row, widths, strict=True))))
    lines.append(f"errors in {', '.join(units) or 'output units'}; contour line/arc: away from "
                 "corners and start (> 0.5 s); contour max/corner contour: over the run and the "
                 "largest at a corner; y* contour: of the prediction; |asym| = rounding "
                 "asymmetry (0 symmetric, 1 cut late); bw = closed-loop bandwidth")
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
           figures: bool = True, html: bool = True,
           corner_threshold: float = contour.CSV_CORNER_DEG) -> dict[str, Any]:
    """Metrics (and figures, and report.html) of every log; writes out/metrics.json; returns
    its content.

    Every log (and its job) is read and measured before `out` is created, so a bad input
    leaves nothing behind. metrics.json has one entry per job and run: two logs of the same
    run are refused (which one counts would otherwise depend on the argument order). A log
    without its side file, given without --job, is measured alone (lqtrack.report.rawlog).
    `corner_threshold` [deg]: the turn above which a vertex of a CSV path is a corner.
    """
    from lqtrack.report import figures as figs
    from lqtrack.report import loop, prediction, rawlog
    from lqtrack.run.runner import measurable, read_log

    by_job: dict[str, tuple[Job, Any, Any, list[RunView]]] = {}
    views: list[RunView] = []
    raw: list[tuple[Path, Log, dict[str, Any]]] = []
    seen: dict[str, Path] = {}

    def once(key: str, path: Path) -> None:
        if key in seen:
            raise InputError(f"{seen[key]} and {path}: both are logs of run {key}; expected "
                             "one log per run (give only the one to measure)")
        seen[key] = path

    for path in logs:
        path = Path(path)
        log = measurable(read_log(path))  # the log itself first: a wrong file is named as such
        if job is None and rawlog.is_raw(path):
            m = rawlog.raw_metrics(path, log, threshold_deg=corner_threshold)
            once(m["run"], path)
            raw.append((path, log, m))
            continue
        meta = run_meta(path, job)
        try:  # the job and run the log names: a refusal says which log led there
            jb = job_for_log(path, meta, job)
            spec = jb.run(meta["run"])
        except InputError as exc:
            raise with_context(exc, str(path)) from None
        once(f"{jb.name}/{spec.name}", path)
        if jb.hash not in by_job:
            reference = build_reference(jb)
            gpath = geometric_path(jb, reference, corner_threshold) if reference.J >= 2 else None
            by_job[jb.hash] = (jb, reference, gpath, [])
        _, reference, gpath, job_views = by_job[jb.hash]
        # measured on the run's own grid (an estimator's rate); figures on the job's
        rjb, rref, log_job = _run_grid(jb, spec, reference, log)
        step = round(jb.T / rjb.T)
        try:
            _columns(log, "r", reference.J)  # the figures plot the reference used
            tables, source = prediction.run_tables(rjb, spec, rref, meta)
            y_pred, u_pred, what = prediction.predicted(rjb, spec, tables)
            m = run_metrics(rjb, spec, rref, log, path=gpath, predicted=(y_pred, what))
        except InputError as exc:
            raise with_context(exc, str(path)) from None
        m["law_info"] = loop.law_summary(rjb, spec, tables)
        bw = m["law_info"]["bandwidth"]
        m["bandwidth_hz"] = None if bw is None else bw / (2 * np.pi)
        m["table"] = {"source": source, "provenance": json.loads(
            json.dumps(tables.provenance, default=json_default))}
        m["log"] = path.name
        m["fault"] = meta.get("fault")
        m["fault_log"] = rawlog.fault_of(log)
        v = RunView(jb, spec, reference, log_job, m, y_pred[::step],
                    None if u_pred is None else u_pred[::step], gpath)
        job_views.append(v)
        views.append(v)
    # metrics.json, the figures and report.html: staged, renamed together once all are written
    outs = files.OutputSet([p for path in logs for p in (path, Path(path).with_name(
        Path(path).name.removesuffix(".log.csv") + ".run.json"))])
    for jb, *_ in by_job.values():
        outs.add_inputs(job_inputs(jb))
    outs.add(out / "metrics.json", "metrics")
    if html:
        outs.add(out / "report.html", "HTML report")
    capture = figs.plots.capture() if figures and html else contextlib.nullcontext({})
    with outs, capture as images:
        outs.mkdir(out)
        job_figs: list[str] = []
        if figures:
            for v in views:
                v.metrics["figures"] = [p.name for p in run_figures(v, out)]
            for jb, reference, _gpath, job_views in by_job.values():
                job_figs += [p.name for p in job_figures(jb, reference, job_views, out)]
            for _path, log, m in raw:
                m["figures"] = [p.name for p in figs.raw_figures(
                    m["run"], log, m, out, corner_threshold)]
        results = [v.metrics for v in views] + [m for *_, m in raw]
        doc = {"tool": "lqtrack", "version": __version__, "figures": job_figs,
               "runs": {(m["run"] if m["job"] is None else f"{m['job']}/{m['run']}"): m
                        for m in results}}
        outs.write_text(out / "metrics.json", json.dumps(doc, indent=1, allow_nan=False) + "\n",
                        "metrics")
        if html:
            from lqtrack.report import html as page

            jobs = [_job_page(jb) for jb, *_ in by_job.values()]
            outs.write_text(out / "report.html",
                            page.render(doc, table_cells(results), jobs, images), "HTML report")
    return doc


def _job_page(jb: Job) -> dict[str, Any]:
    """What report.html shows of a job: its file, hashes, CSV and text."""
    text = files.read_input(jb.path, "job file", files.MAX_JOB_BYTES).decode("utf-8", "replace")
    csv = jb.csv_path()
    return {"name": jb.name, "file": str(jb.path), "hash": jb.hash,
            "run_hashes": dict(jb.run_hashes), "csv": None if csv is None else str(csv),
            "text": text}
