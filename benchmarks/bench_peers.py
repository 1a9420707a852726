"""Peers of lqtrack.solve side by side in one run (issue 16 §4-§5): finite-horizon LQ tracking of
one double-integrator joint (q = 1e4, p = 1, 1 kHz, saw-tooth reference) with the predicted
trajectory, at N = 201, 10^4 and 10^6 samples, for

- lqtrack, method "continuous" and "discrete";
- pydrake's FiniteHorizonLinearQuadraticRegulator, continuous (the Riccati ODE through its
  simulator, RK3 default) and discrete (the difference equation on the ZOH system), with
  x_d = (r, 0): an optional peer, skipped with a note when pydrake is not installed;
- the per-step numpy loop of bench_solver.py (exact Mobius step), timed on min(N, 20000)
  samples and scaled per step;
- a steady gain plus scipy.signal.lfilter by hand: the ARE gain and the adjoint of the
  constant closed loop filtered mode by mode (no finite-horizon gains: a lower bound for a
  careful user).

Each figure: the median of --runs runs (wall), its ratio to lqtrack continuous in the same run,
and the peak memory of one call measured in a fresh process (peak RSS, VmHWM, minus the RSS
after the imports). Beside them, the physical floor: the bytes lqtrack's result holds
written at the memory bandwidth measured here (a large numpy copy).

    python benchmarks/bench_peers.py [--runs 5] [--sizes 201,10000,1000000]  (installed lqtrack)
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np
from scipy.linalg import expm, solve_continuous_are

import lqtrack
from lqtrack.model import plants
from lqtrack.model import references as refs

T = 0.001
Q, P = 1e4, 1.0


def reference(N: int) -> refs.Reference:
    """N samples of a triangle of +-0.5 at 0.5/s (the saw-tooth of §6, period 4 s)."""
    t = np.arange(N) * T
    return refs.samples((1.0 / np.pi) * np.arcsin(np.sin(0.5 * np.pi * t))[:, None], T)


def run_lqtrack(method: str):
    def f(ref):
        return lqtrack.solve(plants.double_integrator(), ref, Q=Q, P=P, method=method)
    return f


def run_drake(discrete: bool):
    from pydrake.systems.controllers import (
        FiniteHorizonLinearQuadraticRegulator,
        FiniteHorizonLinearQuadraticRegulatorOptions,
    )
    from pydrake.systems.primitives import LinearSystem
    from pydrake.trajectories import PiecewisePolynomial

    di = plants.double_integrator()

    def f(ref):
        A, B = di.A, di.B
        if discrete:
            M = np.zeros((3, 3))
            M[:2, :2], M[:2, 2:] = A, B
            E = expm(M * T)
            sys_ = LinearSystem(E[:2, :2], E[:2, 2:], np.eye(2), np.zeros((2, 1)), T)
            Qx, R = T * Q * np.diag([1.0, 0.0]), np.array([[T * P]])
        else:
            sys_ = LinearSystem(A, B, np.eye(2), np.zeros((2, 1)))
            Qx, R = Q * np.diag([1.0, 0.0]), np.array([[P]])
        ctx = sys_.CreateDefaultContext()
        sys_.get_input_port(0).FixValue(ctx, np.zeros(1))
        t = np.asarray(ref.t)
        xd = np.vstack([np.asarray(ref.r)[:, 0], np.zeros(t.size)])
        opt = FiniteHorizonLinearQuadraticRegulatorOptions()
        opt.xd = PiecewisePolynomial.FirstOrderHold(t, xd)
        opt.Qf = np.zeros((2, 2))
        return FiniteHorizonLinearQuadraticRegulator(sys_, ctx, t[0], t[-1], Qx, R, opt)
    return f


def numpy_loop_per_step():
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_solver import numpy_loop

    di = plants.double_integrator()

    def f(ref):
        r = np.asarray(ref.r)[: min(ref.N, 20000), 0]
        numpy_loop(di.A, di.B, di.D, Q, P, r, T)
        return r.size
    return f


def steady_lfilter():
    """ARE gain, then h_k = Phi h_{k+1} + c_k (Phi = e^{Ac^T T}, c_k = -T D^T Q r_k, rectangle
    rule) in the modes of Phi, one lfilter per mode, u_ff = -P^-1 B^T h, and x forwards the
    same way."""
    from scipy.signal import lfilter

    di = plants.double_integrator()

    def f(ref):
        A, B, D = di.A, di.B, di.D
        R = solve_continuous_are(A, B, Q * D.T @ D, np.array([[P]]))
        G = -B.T @ R / P
        Ac = A + B @ G
        r = np.asarray(ref.r)[:, 0]
        Phi = expm(Ac.T * T)
        lam, V = np.linalg.eig(Phi)
        W = np.linalg.inv(V)
        c = -T * Q * np.outer(r, D[0])  # (N, n)
        m = np.empty((r.size, 2), complex)
        for i in range(2):
            m[::-1, i] = lfilter([1.0], [1.0, -lam[i]], (c @ W[i])[::-1])
        h = (m @ V.T).real
        uff = -(h @ B) / P
        Phx = expm(Ac * T)
        lx, Vx = np.linalg.eig(Phx)
        Wx = np.linalg.inv(Vx)
        cx = T * uff @ B.T
        mx = np.empty((r.size, 2), complex)
        for i in range(2):
            mx[:, i] = lfilter([1.0], [1.0, -lx[i]], cx @ Wx[i])
        x = (mx @ Vx.T).real
        return uff, x, x @ D.T, x @ G.T + uff
    return f


PEERS = {
    "lqtrack continuous": lambda: run_lqtrack("continuous"),
    "lqtrack discrete": lambda: run_lqtrack("discrete"),
    "drake continuous": lambda: run_drake(False),
    "drake discrete": lambda: run_drake(True),
    "numpy per-step loop": numpy_loop_per_step,
    "steady gain + lfilter": steady_lfilter,
}


def have_drake() -> bool:
    try:
        import pydrake.systems.controllers  # noqa: F401
    except ImportError:
        return False
    return True


def peak_child(name: str, N: int) -> None:
    """--peak mode: one call of peer `name` at size N; prints the peak RSS growth in MB."""
    f = PEERS[name]()
    ref = reference(N)
    gc.collect()
    base = _rss_mb()
    f(ref)
    # VmHWM, not getrusage: Linux keeps ru_maxrss across exec, so a child would report its
    # parent's peak
    print(json.dumps({"peak_mb": _rss_mb("VmHWM:") - base}))


def _rss_mb(key: str = "VmRSS:") -> float:
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith(key):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def bandwidth_gbs() -> float:
    a = np.ones(1 << 25)
    b = np.empty_like(a)
    best = []
    for _ in range(5):
        t = time.perf_counter()
        np.copyto(b, a)
        best.append(time.perf_counter() - t)
    return 2 * a.nbytes / min(best) / 1e9  # read + write


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--sizes", default="201,10000,1000000")
    ap.add_argument("--peak", nargs=2, metavar=("PEER", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peak:
        peak_child(args.peak[0], int(args.peak[1]))
        return
    load = os.getloadavg()[0]
    with open("/proc/cpuinfo", encoding="utf-8") as f:
        models = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
    bw = bandwidth_gbs()
    print(f"lqtrack {lqtrack.__version__}, {models[0] if models else 'unknown CPU'}, "
          f"{os.cpu_count()} cores, load average {load:.2f}, memory bandwidth {bw:.1f} GB/s "
          f"(numpy copy), median of {args.runs} runs")
    names = list(PEERS)
    if not have_drake():
        print("note: pydrake not installed: the Drake peers are skipped (pip install drake)")
        names = [n for n in names if not n.startswith("drake")]
    rows = []
    for N in (int(s) for s in args.sizes.split(",")):
        ref = reference(N)
        N = ref.N
        fns = {n: PEERS[n]() for n in names}
        times: dict[str, list[float]] = {n: [] for n in names}
        for _ in range(args.runs):  # interleaved: each run of every peer under the same load
            for n in names:
                runs_here = 1 if (n.startswith("drake") and N > 10**5) else None
                if runs_here and times[n]:
                    continue
                gc.collect()
                t = time.perf_counter()
                out = fns[n](ref)
                dt_ = time.perf_counter() - t
                if n == "numpy per-step loop":
                    dt_ *= (N - 1) / (out - 1)  # scaled per step
                times[n].append(dt_)
        sol = fns["lqtrack continuous"](ref)
        nbytes = sum(a.nbytes for a in (sol.G, sol.h, sol.u_ff, sol.x_opt, sol.y_opt,
                                        sol.u_opt))
        floor = nbytes / (bw * 1e9 / 2)  # written once (the copy above counts read + write)
        med = {n: statistics.median(v) for n, v in times.items()}
        print(f"\nN = {N}: lqtrack's result {nbytes / 1e6:.1f} MB, floor (written at the "
              f"bandwidth) {floor * 1e3:.3f} ms")
        for n in names:
            res = subprocess.run([sys.executable, __file__, "--peak", n, str(N)],
                                 capture_output=True, text=True, timeout=3600)
            try:
                peak = json.loads(res.stdout.strip().splitlines()[-1])["peak_mb"]
            except (IndexError, ValueError, KeyError):
                peak = float("nan")
            ratio = med[n] / med["lqtrack continuous"]
            extra = " (scaled from 20000 steps)" if n == "numpy per-step loop" and N > 20000 \
                else (" (1 run)" if n.startswith("drake") and N > 10**5 else "")
            print(f"  {n:24s} {med[n] * 1e3:10.2f} ms  {ratio:9.2f} x lqtrack continuous"
                  f"  peak {peak:8.1f} MB{extra}")
            rows.append((N, n, med[n], ratio, peak))
    print(f"\nload average (1 min) at start {load:.2f}, at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
