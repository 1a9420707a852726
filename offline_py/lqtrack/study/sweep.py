"""Robustness sweeps: the job's laws, each through the compiled controller, on emulated machines
that differ from the tables' model by chosen errors, over a grid, one error at a time, or a
seeded Monte Carlo sample. Runs go in parallel over processes (each a lqtrack._runtime.Hil in
memory: no files per run). Results: one row per (machine, law) with the corner deviation, ramp
error, overshoot and oscillation of lqtrack.report.metrics, the same numbers `lqtrack run` +
`lqtrack report` give for a job with that [truth]."""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job, RunSpec
from lqtrack.job.sweep_section import ABSOLUTE, INTEGER, RELATIVE
from lqtrack.study.simulate import run_log, with_hardware, with_truth

METRICS = ("corner_deviation", "ramp_error", "overshoot", "oscillations", "rms_error")
_FROM = {"corner_deviation": "max_corner_deviation", "ramp_error": "ramp_error",
         "overshoot": "max_overshoot", "oscillations": "max_oscillations",
         "rms_error": "rms_error"}


@dataclass(frozen=True)
class Vary:
    """One varied error: `name` over [lo, hi]."""

    name: str
    lo: float
    hi: float

    @property
    def relative(self) -> bool:
        return self.name in RELATIVE


def parse_vary(text: str) -> Vary:
    """'omega_h=-0.3:0.3' -> Vary; a one-line error saying what was expected."""
    name, eq, rng = text.partition("=")
    name = name.strip()
    if name not in RELATIVE + ABSOLUTE:
        raise InputError(f"--vary {text!r}: unknown error {name!r}, expected one of "
                         f"{', '.join(RELATIVE + ABSOLUTE)}")
    lo_s, colon, hi_s = rng.partition(":")
    try:
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        lo = hi = math.nan
    if not eq or not colon or not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise InputError(f"--vary {text!r}: expected NAME=LO:HI with LO <= HI, e.g. "
                         "omega_h=-0.3:0.3")
    if name in RELATIVE and lo <= -1.0:
        raise InputError(f"--vary {text!r}: a relative error must be > -1 (the machine's "
                         f"{name} > 0)")
    if name in INTEGER and not (lo == int(lo) and hi == int(hi) and 0 <= lo and hi <= 2):
        raise InputError(f"--vary {text!r}: dead_time is whole ticks in 0..2")
    return Vary(name, lo, hi)


def base_value(v: Vary) -> float:
    """The error of the machine that is the model: 0 (or the range's end nearest 0); for
    omega_2, inf (no second resonance), whatever the range."""
    if v.name == "omega_2":
        return math.inf
    return min(max(0.0, v.lo), v.hi)


DEFAULT_VARY = (Vary("omega_h", -0.3, 0.3), Vary("zeta", -0.3, 0.3), Vary("K", -0.3, 0.3),
                Vary("dead_time", 0, 2))


def design(vary: Sequence[Vary], mode: str, *, points: int = 7, samples: int = 1000,
           seed: int = 1) -> np.ndarray:
    """The machines as an (S, len(vary)) array of errors. mode "grid": every combination of
    `points` values per error (integers: each whole value); "single": each error alone on its
    grid, the others at the model (base_value); "monte_carlo": `samples` uniform draws,
    seeded."""
    def grid(v: Vary) -> np.ndarray:
        if v.name in INTEGER:
            return np.arange(int(v.lo), int(v.hi) + 1, dtype=float)
        return np.linspace(v.lo, v.hi, points) if v.hi > v.lo else np.array([v.lo])

    if mode == "grid":
        return np.array(list(itertools.product(*[grid(v) for v in vary])), float)
    if mode == "single":
        base = np.array([base_value(v) for v in vary])
        rows = [base.copy()]
        for i, v in enumerate(vary):
            for x in grid(v):
                if x != base[i]:
                    row = base.copy()
                    row[i] = x
                    rows.append(row)
        return np.array(rows)
    if mode == "monte_carlo":
        rng = np.random.default_rng(seed)
        cols = []
        for v in vary:
            if v.name in INTEGER:
                cols.append(rng.integers(int(v.lo), int(v.hi) + 1, samples).astype(float))
            else:
                cols.append(rng.uniform(v.lo, v.hi, samples))
        return np.column_stack(cols)
    raise InputError(f"sweep mode {mode!r}: expected grid, single or monte_carlo")


def machine(job: Job, vary: Sequence[Vary], errors: Sequence[float]
            ) -> tuple[dict[str, Any], dict[str, Any]]:
    """([truth], [hardware] overrides) of the machine with these errors on top of the job's own
    [truth] (or its [plant] where [truth] is silent)."""
    truth = dict(job.truth)
    hardware: dict[str, Any] = {}
    for v, e in zip(vary, errors, strict=True):
        if v.relative:
            truth[v.name] = truth.get(v.name, job.plant[v.name]) * (1.0 + float(e))
        elif v.name == "valve_asymmetry":
            hardware["valve_asymmetry"] = float(e)
        elif v.name in INTEGER:
            truth[v.name] = int(e)
        elif v.name == "omega_2" and not math.isfinite(e):
            truth.pop("omega_2", None)
        else:
            truth[v.name] = float(e)
    if truth.get("friction", None) == 0.0:
        truth.pop("friction")
    if truth.get("dead_time", None) == 0:
        truth.pop("dead_time")
    return truth, hardware


# ---- the parallel runs ----------------------------------------------------------------------

_STATE: dict[str, Any] = {}


def _init_worker(*args) -> None:
    from lqtrack.solution import scan

    scan.use_one_core()  # the sibling workers have the other cores
    _init(*args)


def _init(job: Job, runs: Sequence[RunSpec], tables: dict[str, Path],
          vary: Sequence[Vary]) -> None:
    from lqtrack.job.jobs import control_period
    from lqtrack.run.pipeline import build_reference

    # each run is measured on its own grid: lq_estimated's is its estimator's rate
    periods = {run.name: control_period(job, run) for run in runs}
    refs = {T: build_reference(dataclasses.replace(job, T=T)) for T in set(periods.values())}
    _STATE.update(job=job, runs=list(runs), tables=tables, vary=list(vary),
                  periods=periods, references={n: refs[T] for n, T in periods.items()})


def measure(job: Job, run: RunSpec, reference: Any, log: dict[str, np.ndarray]
            ) -> dict[str, Any]:
    """The sweep's metrics of one log (lqtrack.report.summary.run_metrics)."""
    from lqtrack.report.summary import run_metrics

    m = run_metrics(job, run, reference, log)
    out = {k: m[src] for k, src in _FROM.items()}
    out["faulted"] = m["faulted"]
    return out


def _chunk(items: Sequence[tuple[int, Sequence[float]]]) -> list[dict[str, Any]]:
    job, vary = _STATE["job"], _STATE["vary"]
    rows = []
    for i, errors in items:
        truth, hardware = machine(job, vary, errors)
        jt = with_truth(job, truth)
        for run in _STATE["runs"]:
            spec = with_hardware(run, hardware) if hardware else run
            reference = _STATE["references"][run.name]
            log = run_log(jt, spec, _STATE["tables"][run.name], axes=reference.J)
            jr = dataclasses.replace(jt, T=_STATE["periods"][run.name])
            rows.append({"sample": i, **{v.name: float(e) for v, e in zip(vary, errors,
                                                                          strict=True)},
                         "run": run.name, "law": run.law, **measure(jr, spec, reference, log)})
    return rows


def sweep(job: Job, runs: Sequence[RunSpec], tables: dict[str, Path], vary: Sequence[Vary],
          errors: np.ndarray, *, workers: int | None = None) -> list[dict[str, Any]]:
    """Every run on every machine (rows of `errors`); `workers` processes (default: the cores).
    Rows in sample order, then run order: the same whatever the number of workers."""
    if job.plant["kind"] != "hydraulic":
        raise InputError(f"{job.path}: a sweep varies the hydraulic joint (7)-(9); this plant "
                         f"is {job.plant['kind']!r}")
    items = [(i, [float(x) for x in row]) for i, row in enumerate(errors)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(items)))
    if workers == 1:
        _init(job, runs, tables, vary)
        return _chunk(items)
    size = max(1, math.ceil(len(items) / (4 * workers)))
    chunks = [items[k:k + size] for k in range(0, len(items), size)]
    with ProcessPoolExecutor(workers, initializer=_init_worker,
                             initargs=(job, list(runs), tables, list(vary))) as pool:
        return [row for part in pool.map(_chunk, chunks) for row in part]


# ---- what the rows say ----------------------------------------------------------------------

def to_csv(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def advantage_limits(rows: Sequence[dict[str, Any]], vary: Sequence[Vary], *, better: str,
                     than: str, metric: str = "corner_deviation") -> dict[str, Any]:
    """For a "single" sweep: along each error alone, where run `better` stops beating run
    `than` on `metric` (linear interpolation of their difference to 0), below and above 0;
    None on a side where it never does within the range."""
    by = {(r["sample"], r["run"]): r for r in rows}
    samples = sorted({r["sample"] for r in rows})
    out: dict[str, Any] = {}
    for v in vary:
        others = [w.name for w in vary if w.name != v.name]
        pts = []
        for s in samples:
            a, b = by.get((s, better)), by.get((s, than))
            if a is None or b is None:
                continue
            if any(a[o] != base_value(w) for o, w in
                   ((w.name, w) for w in vary if w.name in others)):
                continue
            pts.append((a[v.name], a[metric] - b[metric], a[metric] / b[metric]))
        pts.sort()
        x = np.array([p[0] for p in pts])
        d = np.array([p[1] for p in pts])
        ratio = {float(p[0]): float(p[2]) for p in pts}
        out[v.name] = {"ratio": ratio, "below": _crossing(x, d, -1), "above": _crossing(x, d, 1)}
    return out


def _crossing(x: np.ndarray, d: np.ndarray, side: int) -> float | None:
    """Nearest x to 0 on one side where d (better - than) reaches 0 from below."""
    if len(x) == 0:
        return None
    k0 = int(np.argmin(np.abs(x)))
    idx = range(k0, len(x)) if side > 0 else range(k0, -1, -1)
    prev = None
    for k in idx:
        if d[k] >= 0:
            if prev is None:
                return float(x[k])
            return float(x[prev] + (x[k] - x[prev]) * (0 - d[prev]) / (d[k] - d[prev]))
        prev = k
    return None


def summarize(rows: Sequence[dict[str, Any]], vary: Sequence[Vary], runs: Sequence[RunSpec],
              *, mode: str, seed: int) -> dict[str, Any]:
    """Per run: median, 90th percentile and worst of each metric; with both LQ laws, how often
    and (mode "single") up to which error the full-model law beats the simplified one."""
    out: dict[str, Any] = {"mode": mode, "seed": seed, "machines": len({r["sample"] for r in rows}),
                           "runs": len(rows),
                           "vary": [{"name": v.name, "lo": v.lo, "hi": v.hi,
                                     "relative": v.relative} for v in vary], "laws": {}}
    for run in runs:
        mine = [r for r in rows if r["run"] == run.name]
        stats = {}
        for m in METRICS:
            x = np.array([r[m] for r in mine if r[m] is not None], float)
            stats[m] = ({"median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
                         "max": float(x.max())} if len(x) else None)
        stats["faulted"] = sum(bool(r["faulted"]) for r in mine)
        out["laws"][run.name] = {"law": run.law, **stats}
    names = {r.name: r.law for r in runs}
    full = next((n for n, law in names.items() if law == "lq_full"), None)
    simp = next((n for n, law in names.items() if law == "lq_simplified"), None)
    if full and simp:
        by = {(r["sample"], r["run"]): r["corner_deviation"] for r in rows}
        s = sorted({r["sample"] for r in rows})
        wins = [by[(i, full)] < by[(i, simp)] for i in s]
        ratio = np.array([by[(i, full)] / by[(i, simp)] for i in s])
        out["full_vs_simplified"] = {
            "full": full, "simplified": simp, "metric": "corner_deviation",
            "fraction_full_better": float(np.mean(wins)),
            "ratio_median": float(np.median(ratio)), "ratio_max": float(ratio.max())}
        if mode == "single":
            out["full_vs_simplified"]["advantage_vanishes"] = advantage_limits(
                rows, vary, better=full, than=simp)
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """The terminal table: per law, median / 90 % / worst of each metric (×1e3: mrad)."""
    head = f"{'run':22s}" + "".join(f"{m:>26s}" for m in METRICS[:4]) + "  faulted"
    lines = [f"{summary['machines']} machines, {summary['runs']} runs; metrics ×1e3 "
             "(mrad): median / 90 % / max", head]
    for name, s in summary["laws"].items():
        cells = []
        for m in METRICS[:4]:
            v = s[m]
            scale = 1.0 if m == "oscillations" else 1e3
            cells.append("-" if v is None else
                         f"{v['median'] * scale:.2f}/{v['p90'] * scale:.2f}/{v['max'] * scale:.2f}")
        lines.append(f"{name:22s}" + "".join(f"{c:>26s}" for c in cells) + f"  {s['faulted']}")
    fs = summary.get("full_vs_simplified")
    if fs:
        lines.append(f"{fs['full']} beats {fs['simplified']} at the corners on "
                     f"{100 * fs['fraction_full_better']:.1f} % of the machines (deviation "
                     f"ratio median {fs['ratio_median']:.3f}, worst {fs['ratio_max']:.3f})")
        for name, lim in fs.get("advantage_vanishes", {}).items():
            lines.append(f"  {name}: the advantage vanishes at {_edge(lim['below'])} below and "
                         f"{_edge(lim['above'])} above the model")
    return "\n".join(lines)


def _edge(x: float | None) -> str:
    return "no error in the range" if x is None else f"{x:+.3g}"
