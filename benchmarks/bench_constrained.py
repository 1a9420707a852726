"""The two ways a design meets a limit on u, on the same job: time scaling (issue 12 §3, the
baseline) against the constrained optimum (§4, law 7, `limits = "constrained"`).

The job is examples/tr400_constrained.toml: the TR400 joint 1 saw-tooth at 0.5 rad/s under
the full-state LQ law, a 1 V valve (held to 0.95 V), designed to a 10 mrad tolerance. Its
ramps need 1.25 V, so the limit binds on every ramp: time scaling slows them, the constrained
optimum keeps the timing and lags. Per design: the design's wall time (median of --runs; the
constrained one also OSQP's own time), then one compiled run on the emulated plant (no noise):
the worst and rms |r - y| against the reference the run follows, the peak |u| and the cycle
time (first to last corner). Ratios are against time scaling in the same run.

--long N adds the QP alone on a long saw-tooth of N samples (the same plant and bandwidth,
periods of 8 s): OSQP's time with a limit that never binds (2 V) and with the 0.95 V one,
against the unconstrained discrete tracker's solve (lqtrack.solve with the predicted
trajectory) on the same reference, in the same run.

    python benchmarks/bench_constrained.py [--runs 3] [--long 100000]   (the installed lqtrack)
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

JOB = Path(__file__).resolve().parents[1] / "examples" / "tr400_constrained.toml"


def designed(limits: str, runs: int):
    """(Design, median wall s) of the job with [design] limits = `limits`."""
    walls, d = [], None
    for _ in range(runs):
        t = time.perf_counter()
        d = _design(limits)
        walls.append(time.perf_counter() - t)
    return d, statistics.median(walls)


def _design(limits: str):
    from dataclasses import replace

    from lqtrack.design.search import design
    from lqtrack.run.pipeline import load_job

    job = load_job(JOB, design=False)
    job = replace(job, design={**job.design, "limits": limits})
    return design(job, confirm=False)


def compiled(d) -> dict[str, float]:
    """The designed run on the compiled controller: worst and rms |r - y|, peak |u|, faults."""
    from lqtrack.design.contour import logged_deviation
    from lqtrack.run.pipeline import run
    from lqtrack.run.runner import read_log

    name = d.spec.run.name
    with tempfile.TemporaryDirectory(prefix="bench-constrained-") as tmp:
        log = read_log(run(d.job, Path(tmp), only=[name])[name])
    _, dev = logged_deviation(d.job, log)
    return {"worst": float(dev.max()), "rms": float(np.sqrt(np.mean(dev**2))),
            "u_peak": float(np.abs(log["u0"]).max()),
            "faults": int(np.count_nonzero(log["fault_code"]))}


def long_horizon(N: int, omega: float) -> None:
    """OSQP on N samples against the unconstrained tracker's solve."""
    from lqtrack.model import plants, references
    from lqtrack.solution import solver
    from lqtrack.solution.constrained import solve_constrained

    pl = plants.hydraulic(80.0, 0.3, 0.4)
    T = 0.01
    ref = references.sawtooth(0.5, 0.5, max(1, int(N * T / 8)), T, t_start=1.0,
                              t_end=(N - 1) * T)
    r = np.asarray(ref.r, dtype=np.float64).reshape(ref.N, 1, 1)
    t = time.perf_counter()
    sol = solver.solve(pl, ref, Q=(omega / 0.4) ** 2, P=1.0, S=0.0, method="discrete",
                       horizon="infinite")
    base = time.perf_counter() - t
    print(f"long horizon: N = {ref.N} samples, omega = {omega:.4g} rad/s; unconstrained "
          f"tracker {base:.3f} s")
    for u_max in (2.0, 0.95):
        t = time.perf_counter()
        c = solve_constrained(sol, r, np.array([u_max]), sol.x_opt[0])
        wall = time.perf_counter() - t
        print(f"  u_max = {u_max:g} V: {c.active} samples at the limit, {c.windows} windows, "
              f"OSQP {c.solve_time:.3f} s, total {wall:.3f} s ({wall / base:.1f} x the tracker)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--long", type=int, default=0, metavar="N",
                    help="also the QP alone on N samples (0: skip)")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    rows = {}
    for limits in ("time_scaling", "constrained"):
        d, wall = designed(limits, args.runs)
        rows[limits] = (d, wall, compiled(d))
    base_d, base_wall, _ = rows["time_scaling"]
    print(f"{JOB.name}: TR400 saw-tooth 0.5 rad/s, valve 1 V held to 0.95 V, tolerance "
          f"{base_d.spec.tolerance:g} rad; medians of {args.runs} designs")
    head = (f"{'limits':<13} {'design s':>9} {'x':>6} {'OSQP s':>7} {'bandwidth':>10} "
            f"{'worst |r-y|':>12} {'rms':>10} {'peak |u|':>9} {'cycle s':>8} {'x':>6} "
            f"{'faults':>6}")
    print(head)
    print("-" * len(head))
    for limits, (d, wall, res) in rows.items():
        osqp = f"{d.constrained.solve_time:7.3f}" if d.constrained is not None else f"{'-':>7}"
        print(f"{limits:<13} {wall:9.3f} {wall / base_wall:6.2f} {osqp} "
              f"{d.bandwidth:10.4g} {res['worst']:12.5g} {res['rms']:10.4g} "
              f"{res['u_peak']:9.4g} {d.cycle:8.4g} {d.cycle / base_d.cycle:6.3f} "
              f"{res['faults']:6d}")
    c = rows["constrained"][0].constrained
    print(f"constrained: {c.active} of {c.u.shape[0]} samples at the limit, cost "
          f"{c.cost.sum():.6g} (unconstrained {c.cost_free.sum():.6g}), {c.windows} QP "
          f"window(s); cycle time as given {base_d.cycle0:.4g} s")
    if args.long:
        long_horizon(args.long, rows["constrained"][0].bandwidth)
    print(f"load average {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end "
          f"({os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
