"""Closed-loop poles and bandwidth of a run's feedback law, so that laws can be compared.

The loop is the one the runtime closes (lqtrack.job.feasibility.closed_loop): the plant model of
one axis ZOH-discretised at T, the table's feedback G_0 (on the measured output y = D x for the
P laws, on the state otherwise), and the one-sample delay as extra states when configured.

* poles: the eigenvalues z of that sampled loop, with their continuous equivalents s = ln(z)/T
  (none for z = 0, the pure delay), natural frequency |s| and damping -Re(s)/|s|;
* bandwidth: the -3 dB frequency of the feedback loop from a position command entering where
  the measurement does (u = G (x - D^+ r)), |H(e^{jwT})| = |H(1)|/sqrt(2) at the lowest w,
  the feedforward left out (it is what the LQ tracking adds on top of the loop). None when the
  loop is unstable or the gain stays above -3 dB up to the Nyquist frequency pi/T.
"""

from __future__ import annotations

import cmath
import math
from typing import Any

import numpy as np

_P_TABLE_LAWS = ("p_feedback", "fixed_feedback", "p_estimated")  # G acts on y (law 9 too)


def state_gain(table_law: str, G0: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The feedback on the state (m, n) of a table's gain G_0 of one axis."""
    G0 = np.asarray(G0, float)
    return G0 @ D if table_law in _P_TABLE_LAWS else G0


def _loop(Ad: np.ndarray, Bd: np.ndarray, D: np.ndarray, Gx: np.ndarray,
          delay: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, the command input B_r and the output C of the loop u = Gx (x - D^+ r)."""
    from lqtrack.job.feasibility import closed_loop

    Phi = closed_loop(Ad, Bd, Gx, delay)
    F = -Gx @ np.linalg.pinv(D)  # (m, p): the command enters where y does
    n, m = Bd.shape
    if delay:
        Br = np.zeros((n + m, F.shape[1]))
        Br[n:] = F
        C = np.hstack([D, np.zeros((D.shape[0], m))])
    else:
        Br, C = Bd @ F, D
    return Phi, Br, C


def _gain(Phi: np.ndarray, Br: np.ndarray, C: np.ndarray, theta: float) -> float:
    z = cmath.exp(1j * theta)
    H = C @ np.linalg.solve(z * np.eye(Phi.shape[0]) - Phi, Br)
    return float(np.abs(H[0, 0]))


def bandwidth(Phi: np.ndarray, Br: np.ndarray, C: np.ndarray, T: float) -> float | None:
    """The lowest w [rad/s] below pi/T where |H| falls to |H(1)|/sqrt(2) (see module doc)."""
    if float(np.abs(np.linalg.eigvals(Phi)).max()) >= 1.0:
        return None
    target = _gain(Phi, Br, C, 0.0) / math.sqrt(2.0)
    if target == 0.0:
        return None
    grid = np.geomspace(1e-6 * math.pi, math.pi, 2000)  # theta = w T
    prev = 0.0
    for th in grid:
        if _gain(Phi, Br, C, float(th)) < target:
            lo, hi = prev, float(th)  # bisection: |H| - target changes sign once in here
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if _gain(Phi, Br, C, mid) >= target else (lo, mid)
            return 0.5 * (lo + hi) / T
        prev = float(th)
    return None


def loop_summary(Ad: np.ndarray, Bd: np.ndarray, D: np.ndarray, Gx: np.ndarray,
                 delay: bool, T: float) -> dict[str, Any]:
    """Poles (z and s, sorted by |s|), largest |z|, stability and bandwidth [rad/s and Hz] of
    one axis's sampled loop. JSON-able."""
    Phi, Br, C = _loop(Ad, Bd, D, Gx, delay)
    zs = sorted(np.linalg.eigvals(Phi), key=lambda z: (abs(z), z.imag))
    poles = []
    for z in zs:
        p: dict[str, Any] = {"z": [float(z.real), float(z.imag)]}
        if abs(z) > 0.0:
            s = cmath.log(z) / T
            wn = abs(s)
            p.update({"s": [float(s.real), float(s.imag)], "omega_n": float(wn),
                      "zeta": float(-s.real / wn) if wn > 0 else None})
        else:
            p.update({"s": None, "omega_n": None, "zeta": None})
        poles.append(p)
    rho = float(max(abs(z) for z in zs))
    wb = bandwidth(Phi, Br, C, T)
    return {"poles": poles, "max_abs_z": rho, "stable": rho < 1.0,
            "bandwidth": wb, "bandwidth_hz": None if wb is None else wb / (2 * math.pi),
            "delay": bool(delay)}


def law_summary(job: Any, spec: Any, tables: Any) -> dict[str, Any]:
    """The law of one run for metrics.json: the law, its gains and weights (from the table's
    provenance), and the loop of every axis (one entry when all axes have the same gain)."""
    from lqtrack.job.feasibility import _zoh

    Ad, Bd, D = _zoh(job)
    delay = bool(job.run_hardware(spec)["delay"])
    axes = []
    seen: list[np.ndarray] = []
    for j in range(tables.J):
        Gx = state_gain(tables.law, tables.G[0, j], D)
        if any(g.shape == Gx.shape and np.array_equal(g, Gx) for g in seen):
            continue
        seen.append(Gx)
        axes.append({"axes": [j], "gain": Gx.tolist(),
                     **loop_summary(Ad, Bd, D, Gx, delay, job.T)})
    if len(axes) == 1:
        axes[0]["axes"] = list(range(tables.J))
    prov = tables.provenance
    keys = ("Kp", "Q", "P", "S", "method", "horizon", "blend", "feedforward", "model")
    return {"law": spec.law, "table_law": tables.law,
            "parameters": {k: prov[k] for k in keys if k in prov},
            "time_varying_gain": bool(np.shape(tables.G)[0] > 1), "loops": axes,
            "bandwidth": min((a["bandwidth"] for a in axes if a["bandwidth"] is not None),
                             default=None)}
