"""Smooth time scaling of a reference: the geometry kept, the path slowed in windows.

The reference as given, r0(tau), is a function of its own time tau. The scaled reference is
r(t) = r0(tau(t)) with d tau / d t = rho(tau), 0 < rho <= 1 (never faster than given), and

    rho(tau) = prod_i (1 - (1 - rate_i) b_i(tau)),

b_i = 1 on [a_i, b_i] and a raised-cosine ramp to 0 over `ramp_i` seconds on each side: rho
is continuously differentiable, so the scaled reference has no extra velocity jumps and its
acceleration stays bounded. Velocities along the path scale with rho, accelerations with rho^2
(plus rho' terms inside the ramps). docs/method.md, "Time scaling".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from lqtrack.model.references import Reference

Window = Sequence[float]  # (tau_a, tau_b, rate, ramp)
FINE = 2_000_000  # samples of the finely sampled reference r0 the scaled one is read from


def rate(tau: np.ndarray, windows: Sequence[Window]) -> np.ndarray:
    """rho(tau) of the windows (1 outside every window)."""
    rho = np.ones_like(tau, dtype=np.float64)
    for a, b, r, ramp in windows:
        d = np.maximum(a - tau, tau - b)  # > 0 outside [a, b]
        bump = np.where(d <= 0.0, 1.0, np.where(d < ramp, 0.5 * (1.0 + np.cos(
            np.pi * np.clip(d, 0.0, ramp) / ramp)), 0.0))
        rho *= 1.0 - (1.0 - r) * bump
    return rho


class TimeMap:
    """t(tau) and tau(t) of the windows, from t0 on (t = tau before the first window)."""

    def __init__(self, windows: Sequence[Window], t0: float, tau_end: float, step: float
                 ) -> None:
        self.windows = [tuple(float(v) for v in w) for w in windows]
        self.t0 = float(t0)
        ramp = min([w[3] for w in self.windows] or [step])
        h = min(step, ramp / 16.0)  # the cosine ramps resolved by >= 16 points
        n = max(2, math.ceil((tau_end - t0) / h) + 1)
        n = min(n, FINE * 4)
        self.tau = np.linspace(t0, tau_end, n)
        inv = 1.0 / rate(self.tau, self.windows)
        # t(tau) = t0 + int dtau / rho: trapezoidal, exact to O(h^2 rho''): rho is smooth
        self.t = t0 + np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1])
                                                       * np.diff(self.tau))])

    def t_of(self, tau: np.ndarray | float) -> np.ndarray:
        """t of a reference time tau (beyond the end: 1 s of tau is 1 s of t)."""
        tau = np.asarray(tau, dtype=np.float64)
        return np.interp(tau, self.tau, self.t) + np.maximum(tau - self.tau[-1], 0.0)

    def tau_of(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return np.interp(t, self.t, self.tau) + np.maximum(t - self.t[-1], 0.0)

    @property
    def added(self) -> float:
        """Seconds the scaling adds to the reference."""
        return float(self.t[-1] - self.tau[-1])


def scaled(coarse: Reference, fine: Reference, windows: Sequence[Window]
           ) -> tuple[Reference, TimeMap]:
    """The reference `coarse` (r0 on the controller grid) slowed by `windows`, on the same grid
    t_k = t0 + k T, read from `fine` (r0 sampled finely, from t0 to at least the end of
    `coarse`) by linear interpolation; corners and path segments re-timed, the geometry the
    same. Without windows, `coarse` itself."""
    T = coarse.T
    tau_end = coarse.t0 + (coarse.N - 1) * T
    tm = TimeMap(windows, coarse.t0, tau_end, T / 4.0)
    if not windows:
        return coarse, tm
    t_end = float(tm.t_of(tau_end))
    N = math.floor((t_end - coarse.t0) / T + 1e-9) + 1
    t = coarse.t0 + np.arange(N) * T
    tau = np.minimum(tm.tau_of(t), tau_end)
    r0 = np.asarray(fine.r, dtype=np.float64)
    x = (tau - fine.t0) / fine.T
    i = np.clip(np.floor(x).astype(np.int64), 0, fine.N - 2)
    w = (x - i).reshape((-1,) + (1,) * (r0.ndim - 1))
    r = (1.0 - w) * r0[i] + w * r0[i + 1]
    segments = tuple(replace(s, t_start=float(tm.t_of(s.t_start)), t_end=float(tm.t_of(s.t_end)))
                     for s in coarse.segments)
    corners = tuple(float(tm.t_of(c)) for c in coarse.corners)
    return Reference(T=T, t0=coarse.t0, r=r, corners=corners, segments=segments,
                     kind=coarse.kind), tm


def fine_factor(N: int) -> int:
    """Fine samples per controller sample for a reference of N samples: 50, fewer for very long
    references (the fine copy stays within FINE samples)."""
    return int(max(1, min(50, FINE // max(N, 1))))
