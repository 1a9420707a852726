"""Controller tick cost and hardware-in-the-loop throughput of the C++ runtime.

- tick: ns per controller tick alone (`Hil.step_controller`: read card, form x, law, limits,
  checks, write card), 1 and 6 hydraulic joints under the P law (44)/(46), 6 joints under
  state feedback with per-sample gains (lq_discrete, full state measured), and task-space
  computed torque on the 2-link arm (§5).
- HIL: real-time factor (simulated seconds per wall second) of the lockstep loop
  card -> tick -> plant (`Hil.step`), for the 6-joint hydraulic robot and the 2-link arm with a
  1 kHz RK4 plant; and of the `lqtrack-controller` executable end to end, without a per-tick log
  (`--stats-interval`) and with the CSV log.
- baseline, measured in the same run: the same 6-joint P-law HIL loop written in numpy (a
  Python loop of vectorised steps).

Every figure is the median of --repeats runs, in CPU time (the machine these run on is shared;
CPU time is what the work costs, wall time is printed beside the real-time factors).

    python benchmarks/bench_runtime.py [--ticks N] [--repeats R]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.signal import cont2discrete

from lqtrack import _runtime
from lqtrack.run.runner import find_controller
from lqtrack.tables import Tables, write_tables

T = 0.01
N = 6000  # one-minute cyclic program, at_end = "repeat"
OMEGA_H, ZETA, K, KP = 62.8, 0.3, 1.0, 18.5


def median(run: Callable[[], None], repeats: int) -> float:
    """Median CPU time of run(), s: this process's and its children's (the executable), so a
    busy shared machine does not count other processes' time. wall() gives the wall time."""
    samples = []
    for _ in range(repeats):
        c0 = _cpu()
        w0 = time.perf_counter()
        run()
        samples.append(_cpu() - c0)
        _WALL.append(time.perf_counter() - w0)
    return statistics.median(samples)


_WALL: list[float] = []


def wall(repeats: int) -> float:
    """Median wall time of the last median() call's runs, s."""
    return statistics.median(_WALL[-repeats:])


def _cpu() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def reference(J: int) -> np.ndarray:
    t = np.arange(N) * T
    return np.stack([0.5 * np.sin(2 * np.pi * t / 60.0 * (j + 1)) for j in range(J)], axis=1)


def p_tables(J: int) -> Tables:
    r = reference(J)
    return Tables(law="p_feedback", T=T, t0=0.0, G=np.full((1, J, 1, 1), -KP),
                  F=np.full((J, 1, 1), KP), Kv=np.full((J, 1, 1), 1.0 / K), r=r[:, :, None],
                  u_ff=np.zeros((N, J, 1)), h=np.zeros((N, J, 1)))


def lq_tables(J: int) -> Tables:
    r = reference(J)
    G = np.tile(np.array([-KP, -0.05, -1e-4]), (N, J, 1, 1))
    return Tables(law="lq_discrete", T=T, t0=0.0, G=G, F=np.full((J, 1, 1), KP),
                  Kv=np.zeros((J, 1, 1)), r=r[:, :, None], u_ff=np.zeros((N, J, 1)),
                  h=np.zeros((N, J, 3)))


def arm_tables() -> Tables:
    t = np.arange(N) * T
    w = 2 * np.pi / 60.0
    r = np.stack([1.2 + 0.2 * np.cos(w * t), 0.6 + 0.2 * np.sin(w * t)], axis=1)
    g1, g2 = -100.0, -np.sqrt(200.0)
    return Tables(law="computed_torque", T=T, t0=0.0, G=np.tile([g1, g2], (1, 2, 1, 1)),
                  F=np.full((2, 1, 1), -g1), Kv=np.full((2, 1, 1), -g2), r=r[:, :, None],
                  u_ff=np.zeros((N, 2, 1)), h=np.zeros((N, 2, 2)),
                  model=np.array([1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.0833, 0.0833, 9.81]))


def hydraulic_plant(J: int, sense: str = "outputs") -> str:
    return (f'[plant]\nkind = "hydraulic"\naxes = {J}\nomega_h = {OMEGA_H}\nzeta = {ZETA}\n'
            f'K = {K}\nsense = "{sense}"\n[card]\nnoise_std = 1e-5\nseed = 1\n'
            '[controller]\nrate_hz = 100.0\nat_end = "repeat"\n')


ARM_PLANT = ('[plant]\nkind = "two_link_arm"\nq0 = [0.2, 1.2]\nsub_rate = 1000.0\n'
             '[controller]\nrate_hz = 100.0\nat_end = "repeat"\n')


def numpy_hil(ticks: int, J: int = 6) -> None:
    """The 6-joint P-law HIL loop in numpy: the baseline."""
    A = np.array([[0, 1, 0], [0, 0, 1], [0, -OMEGA_H**2, -2 * ZETA * OMEGA_H]])
    B = np.array([[0], [0], [K * OMEGA_H**2]])
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(3), np.zeros((3, 1))), T, method="zoh")
    r = reference(J)
    x = np.zeros((J, 3))
    r_prev = r[0]
    rng = np.random.default_rng(1)
    for k in range(ticks):
        rk = r[k % N]
        y = x[:, 0] + 1e-5 * rng.standard_normal(J)
        u = -KP * y + KP * rk + (rk - r_prev) / (K * T)
        r_prev = rk
        x = x @ Ad.T + u[:, None] * Bd[:, 0]


def numpy_ticks(ticks: int, J: int, nf: int) -> None:
    """The controller tick alone in numpy, the baseline of the tick figures: per tick read the
    card's values, check them, u = G_k x + F r_k + Kv (r_k - r_{k-1}) / T + u_ff_k per joint,
    limit, write (nf = 1: the P law's constant gain; nf = 3: full state, per-sample G_k)."""
    G = np.tile(np.array([-KP, -0.05, -1e-4][:nf]), (N if nf > 1 else 1, J, 1))
    r = reference(J)
    uff = np.zeros((N, J))
    card_in = np.full(J * nf, 1e-3)
    card_out = np.zeros(J)
    limit = np.full(J, 1e6)
    r_prev = r[0]
    for k in range(ticks):
        row = k % N
        y = card_in.copy()
        if not np.all(np.abs(y) <= 1e9):
            raise RuntimeError("sensor fault")
        x = y.reshape(J, nf)
        Gk = G[row if nf > 1 else 0]
        rk = r[row]
        u = np.einsum("jc,jc->j", Gk, x) + KP * rk + (rk - r_prev) / (K * T) + uff[row]
        card_out[:] = np.clip(u, -limit, limit)
        r_prev = rk


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=1_000_000, help="ticks per timed run")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    n, reps = a.ticks, a.repeats
    exe = str(find_controller())
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        cases = {
            "P law, 1 joint": (p_tables(1), hydraulic_plant(1)),
            "P law, 6 joints": (p_tables(6), hydraulic_plant(6)),
            "lq_discrete, 6 joints, full state": (lq_tables(6), hydraulic_plant(6, "state")),
            "computed torque, 2-link arm": (arm_tables(), ARM_PLANT),
        }
        hils = {}
        for i, (name, (tables, plant)) in enumerate(cases.items()):
            write_tables(d / f"t{i}.lqt", tables)
            (d / f"p{i}.toml").write_text(plant)
            hils[name] = (d / f"t{i}.lqt", d / f"p{i}.toml")

        print(f"controller tick alone, median of {reps} x {n} ticks, the cases in turn")
        tick_ns = {}
        runs = {}
        for name, (tpath, ppath) in hils.items():
            runs[name] = _runtime.Hil(tpath, ppath)
            runs[name].step(1)  # one real sample on the card
        # Round-robin, so that a burst of load on the shared machine falls on every case alike.
        samples: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(reps):
            for name, h in runs.items():
                samples[name].append(median(lambda h=h: h.step_controller(n), 1))
        for name in runs:
            tick_ns[name] = statistics.median(samples[name]) / n * 1e9
            print(f"  {name:38s} {tick_ns[name]:8.1f} ns/tick")
        np_ticks = max(1000, n // 50)
        for name, nf in (("P law, 6 joints", 1), ("lq_discrete, 6 joints, full state", 3)):
            s = median(lambda nf=nf: numpy_ticks(np_ticks, 6, nf), reps)
            ns = s / np_ticks * 1e9
            print(f"  {'numpy, ' + name:38s} {ns:8.1f} ns/tick  C++ {ns / tick_ns[name]:,.0f}x "
                  "faster")

        print(f"\nHIL lockstep loop (card + tick + plant), median of {reps} x {n} ticks")
        rtf = {}
        for name in ("P law, 6 joints", "lq_discrete, 6 joints, full state",
                     "computed torque, 2-link arm"):
            tpath, ppath = hils[name]
            h = _runtime.Hil(tpath, ppath)
            s = median(lambda h=h: h.step(n), reps)
            rtf[name] = n * T / s
            print(f"  {name:38s} {s / n * 1e9:8.1f} ns/tick  {rtf[name]:12,.0f}x real time "
                  f"(wall {n * T / wall(reps):,.0f}x)")

        base_ticks = max(1000, n // 50)
        s = median(lambda: numpy_hil(base_ticks), reps)
        base_rtf = base_ticks * T / s
        print(f"  {'numpy baseline, P law, 6 joints':38s} {s / base_ticks * 1e9:8.1f} ns/tick  "
              f"{base_rtf:12,.0f}x real time")
        print(f"  C++ / numpy (6-joint P law): {rtf['P law, 6 joints'] / base_rtf:,.0f}x")

        print(f"\nlqtrack-controller end to end, median of {reps} runs of {n} ticks")
        tpath, ppath = hils["P law, 6 joints"]
        duration = repr(n * T)
        for label, extra in (("no per-tick log (--stats-interval)",
                              ["--stats-interval", repr(n * T)]),
                             ("CSV log", ["--log", str(d / "log.csv")])):
            cmd = [exe, "--tables", str(tpath), "--plant", str(ppath), "--duration", duration,
                   *extra]
            s = median(lambda cmd=cmd: subprocess.run(cmd, check=True, capture_output=True), reps)
            print(f"  6 joints, {label:36s} {n * T / s:12,.0f}x real time "
                  f"(wall {n * T / wall(reps):,.0f}x)")
        tpath, ppath = hils["computed torque, 2-link arm"]
        cmd = [exe, "--tables", str(tpath), "--plant", str(ppath), "--duration", duration,
               "--stats-interval", duration]
        s = median(lambda: subprocess.run(cmd, check=True, capture_output=True), reps)
        print(f"  2-link arm, 1 kHz plant, no per-tick log {n * T / s:12,.0f}x real time "
              f"(wall {n * T / wall(reps):,.0f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
