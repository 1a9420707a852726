"""Identification of the hydraulic joint (7)-(9) from closed-loop data (`lqtrack identify`).

The excitation (lqtrack.study.excitation) runs under the job's P servo through the compiled
controller against the emulated machine; the fit sees only what a user of a real machine has:
the logged controller output u_k, the measured position y_k (encoder, noise), the job's
hardware (D/A, valve limit) and the user's model [plant] as the starting point. The model is
the exact ZOH sampling of (7)-(9) with an optional dead time of d ticks,

    x_{k+1} = Ad x_k + Bd v_{k-d},  y_k = z1_k,  Ad = e^{A T},  Bd = int_0^T e^{A s} ds B,

v the D/A output of u, fitted by output error (the model driven by v alone, residuals
y_k - y^_k) with scipy.optimize.least_squares over log K, log omega_h, log zeta; each d in
0..max_delay is fitted and the smallest residual taken. Output error is consistent in closed
loop here: the measurement noise is white and the model strictly proper, so y_k's noise is
independent of v_0 .. v_{k-1}. Standard errors from the Gauss-Newton covariance
s^2 (J^T J)^{-1}, s^2 = SSR / (N - 3). docs/method.md gives the derivation."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import linalg, optimize, signal

from lqtrack.job.jobs import Job, RunSpec

PARAMS = ("K", "omega_h", "zeta")


@dataclass(frozen=True)
class Data:
    """One identification experiment: v (the valve signal the D/A put out), y (measured), r
    (the servo's reference, the experiment's exogenous input)."""

    T: float
    v: np.ndarray
    y: np.ndarray
    r: np.ndarray | None = None


@dataclass
class Fit:
    """Estimates, their standard errors, the dead time, and how well the model explains data."""

    estimate: dict[str, float]
    stderr: dict[str, float]
    dead_time: int
    rms_residual: float
    fit_percent: float
    costs: dict[int, float] = field(default_factory=dict)  # SSR per dead time tried
    correlation: list[list[float]] = field(default_factory=list)


def zoh(K: float, omega: float, zeta: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the sampled joint y/v(z): the exact ZOH of (7)-(9) with y = z1."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -omega**2, -2.0 * zeta * omega]])
    B = np.array([0.0, 0.0, K * omega**2])
    M = np.zeros((4, 4))
    M[:3, :3] = A * T
    M[:3, 3] = B * T
    E = linalg.expm(M)
    Ad, Bd = E[:3, :3], E[:3, 3:]
    b, a = signal.ss2tf(Ad, Bd, np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1)))
    return np.asarray(b, float)[0], np.asarray(a, float)


def simulate(theta: Mapping[str, float], v: np.ndarray, T: float, dead_time: int = 0
             ) -> np.ndarray:
    """y^_k of the model from rest, driven by v_{k - dead_time}."""
    b, a = zoh(theta["K"], theta["omega_h"], theta["zeta"], T)
    vd = np.concatenate([np.zeros(dead_time), v[:len(v) - dead_time]]) if dead_time else v
    return signal.lfilter(b, a, vd)


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """100 (1 - |y - y^| / |y - mean y|): 100 is a perfect fit (the NRMSE fit)."""
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean())))


def _fit_one(data: Data, start: Mapping[str, float], dead_time: int) -> tuple[Any, float]:
    def resid(p: np.ndarray) -> np.ndarray:
        th = dict(zip(PARAMS, np.exp(p), strict=True))
        return data.y - simulate(th, data.v, data.T, dead_time)

    best = None
    for w_scale in (1.0, 0.7, 1.4):
        for z_scale in (1.0, 0.5, 2.0):
            p0 = np.log([start["K"], start["omega_h"] * w_scale, start["zeta"] * z_scale])
            res = optimize.least_squares(resid, p0, method="lm", x_scale=1.0, xtol=1e-12,
                                         ftol=1e-12)
            if best is None or res.cost < best.cost:
                best = res
    assert best is not None
    return best, float(2.0 * best.cost)


def fit(data: Data, start: Mapping[str, float], *, max_delay: int = 0) -> Fit:
    """The output-error fit of (K, omega_h, zeta) and of the dead time d in 0..max_delay,
    starting from the user's model `start` (several starts around it: the cost has local
    minima in omega_h and zeta)."""
    results = {d: _fit_one(data, start, d) for d in range(max_delay + 1)}
    d = min(results, key=lambda k: results[k][1])
    res, ssr = results[d]
    theta = np.exp(res.x)
    N, p = len(data.y), len(PARAMS)
    s2 = ssr / (N - p)
    cov_log = s2 * np.linalg.inv(res.jac.T @ res.jac)
    se = theta * np.sqrt(np.diag(cov_log))  # d theta = theta d log theta
    sd = np.sqrt(np.diag(cov_log))
    corr = (cov_log / np.outer(sd, sd)).tolist()
    est = dict(zip(PARAMS, map(float, theta), strict=True))
    yhat = simulate(est, data.v, data.T, d)
    return Fit(estimate=est, stderr=dict(zip(PARAMS, map(float, se), strict=True)),
               dead_time=d, rms_residual=float(math.sqrt(ssr / N)),
               fit_percent=fit_percent(data.y, yhat),
               costs={k: v[1] for k, v in results.items()}, correlation=corr)


def dac_output(job: Job, run: RunSpec, u: np.ndarray) -> np.ndarray:
    """What the card's D/A and the valve limit make of the controller's outputs u (the job's
    [hardware]; docs/runtime-config.md: clamp, nearest code), one tick later with
    hardware.delay."""
    hw = job.run_hardware(run)
    v = np.asarray(u, float).copy()
    lim = hw["output_limit"]
    if lim is not None and math.isfinite(lim):
        v = np.clip(v, -lim, lim)
    dac = hw["dac_limit"]
    if dac is not None and math.isfinite(dac):
        v = np.clip(v, -dac, dac)
        if hw["dac_bits"]:
            codes = 2.0 ** hw["dac_bits"]
            lsb = 2.0 * dac / codes
            v = -dac + np.clip(np.round((v + dac) / lsb), 0.0, codes - 1.0) * lsb
    vmax = hw["valve_limit"]
    if vmax is not None and math.isfinite(vmax):
        v = np.clip(v, -vmax, vmax)
    if hw["delay"]:
        v = np.concatenate([[0.0], v[:-1]])
    return v


def data_from_log(job: Job, run: RunSpec, log: Mapping[str, np.ndarray]) -> Data:
    """The fit's data from a run's log: the measured y0 and the D/A output of u0 (never ytrue)."""
    return Data(T=job.T, v=dac_output(job, run, log["u0"]), y=np.asarray(log["y0"], float),
                r=np.asarray(log["r0"], float))


def three_sigma(fit_: Fit, truth: Mapping[str, float]) -> dict[str, bool]:
    """Whether each true value lies within 3 standard errors of its estimate (tests, reports
    on emulated machines)."""
    return {k: abs(fit_.estimate[k] - truth[k]) <= 3.0 * fit_.stderr[k] for k in PARAMS}


def start_from(job: Job) -> dict[str, float]:
    """The fit's starting point: the user's model [plant] (never [truth])."""
    return {k: float(job.plant[k]) for k in PARAMS}


def parameter_table(fit_: Fit, names: Sequence[str] = PARAMS) -> list[str]:
    return [f"{k:8s} {fit_.estimate[k]:.6g} ± {fit_.stderr[k]:.3g} (1σ, "
            f"{100 * fit_.stderr[k] / fit_.estimate[k]:.2f} %)" for k in names]
