"""Algebraic Riccati and Stein equations of every axis at once by doubling.

scipy's ARE solvers (a QZ decomposition of the 2n-pencil, per axis, with argument checks)
cost about 2 ms for a 2-state axis; the doubling iterations below are a dozen products of
(n, n) matrices per axis. They run compiled (lqtrack._runtime, bindings/small_solve.cpp): in
numpy each of those products was a few microseconds of call overhead on a (2, 2) matrix, the
whole cost of a short problem (issue 16 §4). They are only used where they converge to a finite
answer with a stable closed loop and a small residual; the callers fall back on scipy otherwise.

Structure-preserving doubling (SDA) for the DARE X = H + A^T X (I + G X)^-1 A (G = B R^-1 B^T,
H = Q): A_{k+1} = A_k (I + G_k H_k)^-1 A_k, G_{k+1} = G_k + A_k (I + G_k H_k)^-1 G_k A_k^T,
H_{k+1} = H_k + A_k^T H_k (I + G_k H_k)^-1 A_k; H_k -> X quadratically, as A_k ~ Ac^(2^k), and
it stops when H_k changes by at most 1e-15 relative (64 doublings at most). The CARE
A^T X + X A - X G X + H = 0 is first mapped to that form by the Cayley transform with a shift
gamma = max(2 |A|_F, (|G|_F |H|_F)^(1/4)) (about the closed loop's speed, beyond A's own
eigenvalues): its stable closed-loop eigenvalues go inside the unit circle. An answer counts
only with a stable closed loop and a residual within 1e-11 of the equation's largest term.
"""

from __future__ import annotations

import numpy as np

from lqtrack import _runtime


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Stabilizing X of A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0 per axis
    (A (J, n, n), B (J, n, m), Q (J, n, n), R (J, m, m)); None where the doubling does not
    give it (no convergence, closed loop not stable, residual too large)."""
    return _runtime.small_dare(A, B, Q, R)


def care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Stabilizing X of A^T X + X A - X B R^-1 B^T X + Q = 0 per axis, as dare."""
    return _runtime.small_care(A, B, Q, R)


def stein(A: np.ndarray, S: np.ndarray) -> np.ndarray | None:
    """L = A L A^T + S per axis (spectral radius of A < 1) by doubling the series
    sum A^k S (A^T)^k (L_{k+1} = L_k + P_k L_k P_k^T, P_{k+1} = P_k^2, until the increment is
    1e-17 relative); None if it does not converge."""
    return _runtime.small_stein(A, S)


def lyapunov(Ac: np.ndarray, S: np.ndarray) -> np.ndarray | None:
    """W of Ac W + W Ac^T + S = 0 per axis (Ac stable), through the Cayley transform
    W = F W F^T + 2 gamma U S U^T, U = (Ac - gamma I)^-1, F = U (Ac + gamma I), gamma = |Ac|_F,
    solved by stein; None if that fails or leaves a residual."""
    return _runtime.small_lyapunov(Ac, S)
