"""The steady-state Kalman filter of laws lq_estimated (8) and p_estimated (9), off-line.

Per axis, the joint (7)-(9) sampled with a zero-order hold at the card's period Te:

    x_{i+1} = Phi x_i + Gamma (u_i + w_i),   y_i = C x_i + v_i,
    w_i ~ N(0, sigma_w^2) (valve-input disturbance), v_i ~ N(0, sigma_v^2) (sensor noise and
    encoder quantisation, sigma_v^2 = noise_std^2 + q^2 / 12).

The a-priori error covariance P is the stabilising solution of the filter's algebraic Riccati
equation P = Phi P Phi^T - Phi P C^T (C P C^T + R)^-1 C P Phi^T + W, W = sigma_w^2 Gamma Gamma^T,
R = sigma_v^2 I; the gain of the corrected estimate xhat = xbar + L (y - C xbar) is
L = P C^T (C P C^T + R)^-1, and its error covariance (I - L C) P. The runtime
(cpp/core/src/estimator.cpp) applies L at every card sample; docs/method.md has the derivation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are

from lqtrack.errors import InputError, SolverError
from lqtrack.solution.discrete import zoh


@dataclass(frozen=True)
class KalmanDesign:
    """One axis' filter: the sampled model, the gain and the two error covariances."""

    Te: float
    Phi: np.ndarray      # (n, n)
    Gamma: np.ndarray    # (n, m)
    C: np.ndarray        # (p, n)
    L: np.ndarray        # (n, p) gain of the corrected estimate
    P_prior: np.ndarray  # (n, n) error covariance of the prediction xbar
    P_post: np.ndarray   # (n, n) error covariance of the corrected estimate xhat
    sigma_w: float
    sigma_v: float

    def system_matrix(self) -> np.ndarray:
        """[[Phi, Gamma], [C, 0]], the table's est_model block of one axis."""
        n, m = self.Gamma.shape
        p = self.C.shape[0]
        M = np.zeros((n + p, n + m))
        M[:n, :n], M[:n, n:], M[n:, :n] = self.Phi, self.Gamma, self.C
        return M


def measurement_std(noise_std: float, quantization: float) -> float:
    """sigma_v of the card: Gaussian noise plus a uniform quantisation error of variance q^2/12."""
    return math.sqrt(noise_std**2 + quantization**2 / 12.0)


def kalman_design(A: np.ndarray, B: np.ndarray, C: np.ndarray, Te: float, sigma_w: float,
                  sigma_v: float) -> KalmanDesign:
    """The steady-state filter of x' = A x + B (u + w), y = C x + v sampled at Te."""
    if not (sigma_w > 0 and sigma_v > 0 and math.isfinite(sigma_w) and math.isfinite(sigma_v)):
        raise InputError(f"estimator: process and measurement noise must be finite and > 0, "
                         f"got {sigma_w!r} and {sigma_v!r}")
    A, B, C = (np.asarray(M, float) for M in (A, B, C))
    Phi, Gamma = (E[0] for E in zoh(A[None], B[None], Te))
    n, p = A.shape[0], C.shape[0]
    W = sigma_w**2 * Gamma @ Gamma.T
    R = sigma_v**2 * np.eye(p)
    try:
        P = solve_discrete_are(Phi.T, C.T, W, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SolverError(f"estimator: the filter's Riccati equation has no stabilising "
                          f"solution at Te = {Te:g} s ({exc})") from None
    P = 0.5 * (P + P.T)
    S = C @ P @ C.T + R
    L = np.linalg.solve(S, C @ P).T  # P C^T S^-1 (S and P symmetric)
    P_post = (np.eye(n) - L @ C) @ P
    P_post = 0.5 * (P_post + P_post.T)
    if not (np.all(np.isfinite(L)) and np.all(np.linalg.eigvalsh(P) > -1e-12 * np.abs(P).max())):
        raise SolverError(f"estimator: no finite positive filter at Te = {Te:g} s")
    return KalmanDesign(Te=Te, Phi=Phi, Gamma=Gamma, C=C, L=L, P_prior=P, P_post=P_post,
                        sigma_w=float(sigma_w), sigma_v=float(sigma_v))


def estimator_sections(design: KalmanDesign, J: int) -> dict[str, Any]:
    """The Tables fields est_model, est_gain, est_period for J identical axes."""
    return {"est_model": np.repeat(design.system_matrix()[None], J, axis=0),
            "est_gain": np.repeat(design.L[None], J, axis=0), "est_period": design.Te}


def closed_loop_covariance(design: KalmanDesign, G: np.ndarray, sigma_w_true: float,
                           sigma_v_true: float) -> np.ndarray:
    """Steady covariance of [x - x_opt; x - xhat] for u = G xhat + u_ff under the true noise
    (the deviation from the predicted trajectory is driven by w and by the estimation error).
    Returned (2n, 2n); its top-left block is the tracking deviation's covariance."""
    from scipy.linalg import solve_discrete_lyapunov

    Phi, Gam, C, L = design.Phi, design.Gamma, design.C, design.L
    n = Phi.shape[0]
    I = np.eye(n)
    # d = x - x_opt, e = x - xhat (corrected). xhat = x - e, so u - u_opt = G (d - e) with
    # x_opt's own law u_opt = G x_opt + u_ff. Prediction error: ebar' = Phi e + Gamma w;
    # correction: e' = (I - L C) ebar' - L v'.
    #   d' = (Phi + Gam G) d - Gam G e + Gam w
    #   e' = (I - L C) Phi e + (I - L C) Gam w - L v'
    A = np.block([[Phi + Gam @ G, -Gam @ G], [np.zeros((n, n)), (I - L @ C) @ Phi]])
    Bw = np.vstack([Gam, (I - L @ C) @ Gam])
    Bv = np.vstack([np.zeros((n, C.shape[0])), -L])
    Q = sigma_w_true**2 * Bw @ Bw.T + sigma_v_true**2 * Bv @ Bv.T
    return solve_discrete_lyapunov(A, Q)
