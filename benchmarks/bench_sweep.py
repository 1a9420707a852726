"""Throughput of `lqtrack sweep`: runs per second of the TR400 saw-tooth (examples/tr400.toml,
1100 ticks per run) under the LQ laws on Monte Carlo machines (omega_h, zeta, K +-30 %, dead time
0-2 ticks), through the compiled controller in memory, with 1 and 2 worker processes; the
baseline, measured in the same run: the same runs one `lqtrack-controller` process each, as a
shell loop over PLANT.toml files would (PLANT.toml and log written, log read back and
measured).

Every figure is the median of --repeats runs in wall time (a sweep is waited for); the machine's
load average is printed with them, since the machine these run on is shared.

    python benchmarks/bench_sweep.py [--samples N] [--repeats R]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from lqtrack.demo import job_path
from lqtrack.job.plant_config import plant_toml
from lqtrack.report.summary import run_metrics
from lqtrack.run.pipeline import build_reference, generate, load_job
from lqtrack.run.runner import read_log, run_controller
from lqtrack.study import sweep
from lqtrack.study.simulate import with_truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--baseline-samples", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    job = load_job(job_path("tr400"))
    runs = [job.run("lq_simplified"), job.run("lq_full")]
    vary = list(sweep.DEFAULT_VARY)
    errors = sweep.design(vary, "monte_carlo", samples=args.samples, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        tables = generate(job, out, [r.name for r in runs])
        rate = {}
        for workers in (1, 2):
            times, cpu = [], []
            for _ in range(args.repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                rows = sweep.sweep(job, runs, tables, vary, errors, workers=workers)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            rate[workers] = len(rows) / statistics.median(times)
            if workers == 1:  # all in this process: its CPU time is the work
                cpu_ms = 1e3 * statistics.median(cpu) / len(rows)
        reference = build_reference(job)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            n = 0
            for i in range(args.baseline_samples):
                truth, _ = sweep.machine(job, vary, errors[i])
                jt = with_truth(job, truth)
                for r in runs:
                    plant = out / "p.plant.toml"
                    plant.write_text(plant_toml(jt, r, axes=1))
                    log = out / "p.log.csv"
                    run_controller(tables[r.name], plant, log)
                    run_metrics(jt, r, reference, read_log(log))
                    n += 1
            times.append(time.perf_counter() - t0)
        base = n / statistics.median(times)
    load = os.getloadavg()[0]
    print(f"sweep, {len(rows)} runs of {reference.N} ticks (load average {load:.1f}):")
    print(f"  in memory, 1 process : {rate[1]:8.0f} runs/s ({rate[1] / base:.0f}x the baseline), "
          f"{cpu_ms:.2f} ms CPU per run")
    print(f"  in memory, 2 processes: {rate[2]:8.0f} runs/s ({rate[2] / base:.0f}x)")
    print(f"  baseline, one lqtrack-controller process per run: {base:.1f} runs/s")


if __name__ == "__main__":
    main()
