"""Time lqtrack.solve on long finite horizons against a plain per-step numpy Riccati loop.

Cases (issue 3): one double-integrator joint, 1000 s at 1 kHz (1e6 samples), finite horizon
with time-varying gains (target: tables < 0.1 s, peak memory < 200 MB); six joints x 1 hour
at 100 Hz (target < 0.5 s). "tables" = solve(..., predict=False): G, h, u_ff; "with x_opt"
adds the predicted trajectory (19). The baseline is the textbook loop, one exact Riccati
step (matrix-exponential Mobius step) and one h step per sample in numpy, timed on a shorter
horizon in the same run and scaled per step. Issue 16's targets: with the predicted trajectory
<= 50 ms for both methods at 1e6 samples, <= 100 ms for the six joints. Prints medians of
several runs, wall and CPU (CPU time counts both cores: on two, the long recursions run in
halves and G's constant rows on the second core, so the wall time is below the CPU time; on a
busy machine compare the CPU times), peak memory (tracemalloc), the floors (the result's bytes
written at the measured bandwidth, and into newly allocated memory) and the load average at
the start and end of the run.

Then the peers side by side at 201, 10^4 and 10^6 samples (benchmarks/bench_peers.py: Drake's
FiniteHorizonLinearQuadraticRegulator continuous and discrete when pydrake is installed, the
numpy loop, a steady gain plus lfilter by hand; --no-peers skips them).

    python benchmarks/bench_solver.py [--runs 5] [--no-peers]   (the installed lqtrack)
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import time
import tracemalloc

import numpy as np
from scipy.linalg import expm

import lqtrack
from bench_peers import bandwidth_gbs
from lqtrack.model import plants
from lqtrack.model import references as refs


def timed(fn, runs: int) -> tuple[float, float]:
    """Median wall and CPU seconds of fn() over runs."""
    wall, cpu = [], []
    for _ in range(runs):
        gc.collect()
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def peak_mb(fn) -> float:
    """Peak traced memory (MB) of one fn() call."""
    gc.collect()
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return peak


def numpy_loop(A, B, D, q, p, r, T):
    """Plain per-step baseline: R_k by the exact Mobius step, h_k by the exact adjoint step
    with r affine on the sample (as exact as lqtrack, but one numpy iteration per sample)."""
    n = A.shape[0]
    Sig = B @ B.T / p
    H = np.block(
        [
            [A, -Sig, np.zeros((n, 2))],
            [-q * D.T @ D, -A.T, q * D.T, np.zeros((n, 1))],
            [np.zeros((1, 2 * n + 1)), np.ones((1, 1))],
            [np.zeros((1, 2 * n + 2))],
        ]
    )
    Psi = expm(-H * T)
    P11, P12, P21, P22 = (
        Psi[:n, :n],
        Psi[:n, n : 2 * n],
        Psi[n : 2 * n, :n],
        Psi[n : 2 * n, n : 2 * n],
    )
    P1r, P2r = Psi[:n, 2 * n :], Psi[n : 2 * n, 2 * n :]
    N = r.shape[0]
    R = np.zeros((n, n))
    h = np.zeros(n)
    G = np.empty((N, 1, n))
    hs = np.empty((N, n))
    G[-1] = -B.T @ R / p
    hs[-1] = h
    for k in range(N - 2, -1, -1):
        z = np.array([r[k + 1], (r[k + 1] - r[k]) / T])
        M = P11 + P12 @ R
        c = P12 @ h + P1r @ z
        e = P22 @ h + P2r @ z
        R = np.linalg.solve(M.T, (P21 + P22 @ R).T).T
        h = e - R @ c
        G[k] = -B.T @ R / p
        hs[k] = h
    return G, hs


def result_bytes(sol) -> int:
    """Bytes of the tables and the predicted trajectory a solve returns."""
    return sum(a.nbytes for a in (sol.G, sol.h, sol.u_ff, sol.x_opt, sol.y_opt, sol.u_opt))


def fresh_floor(sol, runs: int) -> tuple[float, float]:
    """Median wall and CPU seconds to write arrays of the result's shapes into newly allocated
    memory (np.empty then fill): the floor including the first touch of every page, which a
    result that did not exist before cannot avoid."""
    shapes = [a.shape for a in (sol.G, sol.h, sol.u_ff, sol.x_opt, sol.y_opt, sol.u_opt)]
    return timed(lambda: [np.empty(sh).fill(1.0) for sh in shapes], runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-peers", action="store_true")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    with open("/proc/cpuinfo", encoding="utf-8") as f:
        models = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
    cpu = models[0] if models else "unknown CPU"
    print(
        f"lqtrack {lqtrack.__version__}, {cpu}, {os.cpu_count()} cores (nproc), load average"
        f" {load:.2f}, median of {args.runs} runs (wall / CPU = time.process_time)"
    )

    di = plants.double_integrator()
    # case 1: 1 joint, 1000 s at 1 kHz, saw-tooth +-0.5 at 0.5/s
    ref1 = refs.sawtooth(0.5, 0.5, 249, 0.001, t_start=0.5, t_end=1000.0)
    ref_w, ref_c = timed(
        lambda: refs.sawtooth(0.5, 0.5, 249, 0.001, t_start=0.5, t_end=1000.0), args.runs
    )
    N1 = ref1.N
    tab_w, tab_c = timed(lambda: lqtrack.solve(di, ref1, Q=1e4, P=1.0, predict=False), args.runs)
    full_w, full_c = timed(lambda: lqtrack.solve(di, ref1, Q=1e4, P=1.0), args.runs)
    disc_w, disc_c = timed(
        lambda: lqtrack.solve(di, ref1, Q=1e4, P=1.0, method="discrete"), args.runs)
    bw = bandwidth_gbs()
    sol1 = lqtrack.solve(di, ref1, Q=1e4, P=1.0)
    floor1 = result_bytes(sol1) / (bw * 1e9 / 2)
    fresh1 = fresh_floor(sol1, args.runs)
    del sol1
    peak_tab = peak_mb(lambda: lqtrack.solve(di, ref1, Q=1e4, P=1.0, predict=False))
    peak_full = peak_mb(lambda: lqtrack.solve(di, ref1, Q=1e4, P=1.0))

    # baseline on 20000 samples of the same problem, scaled per step
    Nb = 20000
    rb = ref1.r[:Nb, 0]
    base_w, base_c = timed(lambda: numpy_loop(di.A, di.B, di.D, 1e4, 1.0, rb, 0.001), 3)
    per_step_w = base_w / (Nb - 1)
    per_step_c = base_c / (Nb - 1)
    # the baseline computes the same tables: check it agrees (a benchmark of wrong numbers
    # would be worthless)
    Gb, hb = numpy_loop(di.A, di.B, di.D, 1e4, 1.0, rb, 0.001)
    short = lqtrack.solve(di, refs.samples(rb, 0.001), Q=1e4, P=1.0, predict=False)
    agree = max(
        np.abs(short.G[:, 0] - Gb).max() / 100.0,
        np.abs(short.h[:, 0] - hb).max() / np.abs(hb).max(),
    )

    print(f"\ncase 1: double integrator, 1 joint, 1000 s at 1 kHz, finite horizon, N = {N1}")
    print(
        f"  reference construction            {ref_w * 1e3:8.1f} ms wall {ref_c * 1e3:8.1f} ms CPU"
        f"   target < 1/3 of the tables ({ref_c / tab_c:.2f} CPU)"
    )
    print(
        f"  tables (G, h, u_ff)               {tab_w * 1e3:8.1f} ms wall {tab_c * 1e3:8.1f} ms CPU"
        f"   target < 100 ms"
    )
    print(
        f"  tables + predicted trajectory     {full_w * 1e3:8.1f} ms wall "
        f"{full_c * 1e3:8.1f} ms CPU   target <= 50 ms"
    )
    print(
        f"  discrete method, with trajectory  {disc_w * 1e3:8.1f} ms wall {disc_c * 1e3:8.1f} ms"
        " CPU   target <= 50 ms"
    )
    print(
        f"  physical floor                    {floor1 * 1e3:8.1f} ms: the result's bytes written"
        f" at {bw:.1f} GB/s (a numpy copy measured now)"
    )
    print(
        f"  floor in fresh memory             {fresh1[0] * 1e3:8.1f} ms wall {fresh1[1] * 1e3:8.1f}"
        " ms CPU: the same bytes into newly allocated arrays (first touch of every page)"
    )
    print(
        f"  peak memory (tracemalloc)         {peak_tab:8.1f} MB tables, {peak_full:.1f} MB with"
        f" x_opt   target < 200 MB"
    )
    print(
        f"  numpy per-step loop               {per_step_w * 1e6:8.2f} us/step wall"
        f" ({per_step_c * 1e6:.2f} CPU), {per_step_w * (N1 - 1):.2f} s for N"
    )
    print(
        f"  ratio loop / lqtrack tables       {per_step_w * (N1 - 1) / tab_w:8.1f} x wall"
        f" {per_step_c * (N1 - 1) / tab_c:8.1f} x CPU"
    )
    print(
        f"  ratio loop / lqtrack with x_opt   {per_step_w * (N1 - 1) / full_w:8.1f} x wall"
        f" {per_step_c * (N1 - 1) / full_c:8.1f} x CPU"
    )
    print(f"  baseline vs lqtrack (20000 steps) {agree:8.1e} max relative difference")

    # case 2: 6 joints x 1 h at 100 Hz, per-joint bandwidths 5..15 rad/s
    J = 6
    T2 = 0.01
    t2 = np.arange(round(3600.0 / T2) + 1) * T2
    r2 = np.stack([0.3 * np.sin(0.2 * (j + 1) * t2) for j in range(J)], -1)
    ref2 = refs.samples(r2, T2)
    Q2 = [(5.0 + 2.0 * j) ** 4 for j in range(J)]
    tab2_w, tab2_c = timed(lambda: lqtrack.solve(di, ref2, Q=Q2, predict=False), args.runs)
    full2_w, full2_c = timed(lambda: lqtrack.solve(di, ref2, Q=Q2), args.runs)
    sol2 = lqtrack.solve(di, ref2, Q=Q2)
    floor2 = result_bytes(sol2) / (bw * 1e9 / 2)
    fresh2 = fresh_floor(sol2, args.runs)
    del sol2
    peak2_tab = peak_mb(lambda: lqtrack.solve(di, ref2, Q=Q2, predict=False))
    peak2_full = peak_mb(lambda: lqtrack.solve(di, ref2, Q=Q2))
    rb2 = r2[:20000, 0]
    base2_w, base2_c = timed(lambda: numpy_loop(di.A, di.B, di.D, Q2[0], 1.0, rb2, T2), 3)
    steps2 = J * (ref2.N - 1)
    print(
        f"\ncase 2: double integrator, {J} joints x 1 h at 100 Hz, finite horizon, "
        f"N = {ref2.N} per joint"
    )
    print(
        f"  tables (G, h, u_ff)               {tab2_w * 1e3:8.1f} ms wall {tab2_c * 1e3:8.1f} ms"
        f" CPU   target < 500 ms"
    )
    print(
        f"  tables + predicted trajectory     {full2_w * 1e3:8.1f} ms wall {full2_c * 1e3:8.1f} ms"
        f" CPU   target <= 100 ms"
    )
    print(f"  physical floor                    {floor2 * 1e3:8.1f} ms")
    print(f"  floor in fresh memory             {fresh2[0] * 1e3:8.1f} ms wall"
          f" {fresh2[1] * 1e3:8.1f} ms CPU")
    print(
        f"  peak memory (tracemalloc)         {peak2_tab:8.1f} MB tables, {peak2_full:.1f} MB with"
        " x_opt"
    )
    print(
        f"  numpy per-step loop               {base2_w / 19999 * 1e6:8.2f} us/step wall"
        f" ({base2_c / 19999 * 1e6:.2f} CPU), {base2_w / 19999 * steps2:.2f} s for N J"
    )
    print(
        f"  ratio loop / lqtrack tables       {base2_w / 19999 * steps2 / tab2_w:8.1f} x wall"
        f" {base2_c / 19999 * steps2 / tab2_c:8.1f} x CPU"
    )
    print(
        f"  ratio loop / lqtrack with x_opt   {base2_w / 19999 * steps2 / full2_w:8.1f} x wall"
        f" {base2_c / 19999 * steps2 / full2_c:8.1f} x CPU"
    )
    print(f"\nload average (1 min) at start {load:.2f}, at end {os.getloadavg()[0]:.2f}")
    if not args.no_peers:
        import subprocess
        import sys

        peers = os.path.join(os.path.dirname(os.path.abspath(__file__)), "bench_peers.py")
        print("\npeers side by side (bench_peers.py)", flush=True)
        subprocess.run([sys.executable, peers, "--runs", str(args.runs)], check=True)


if __name__ == "__main__":
    main()
