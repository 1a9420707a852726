"""Algebraic Riccati and Stein equations of every axis at once by doubling.

scipy's ARE solvers (a QZ decomposition of the 2n-pencil, per axis, with argument checks)
cost about 2 ms for a 2-state axis; the doubling iterations below are a dozen batched
products of (J, n, n) stacks, a few hundred microseconds for all axes together. They are
only used where they converge to a finite answer with a stable closed loop and a small
residual; the callers fall back on scipy otherwise.

Structure-preserving doubling (SDA) for the DARE X = H + A^T X (I + G X)^-1 A (G = B R^-1 B^T,
H = Q): A_{k+1} = A_k (I + G_k H_k)^-1 A_k, G_{k+1} = G_k + A_k (I + G_k H_k)^-1 G_k A_k^T,
H_{k+1} = H_k + A_k^T H_k (I + G_k H_k)^-1 A_k; H_k -> X quadratically, as A_k ~ Ac^(2^k).
The CARE A^T X + X A - X G X + H = 0 is first mapped to that form by the Cayley transform
with a shift gamma > 0 (its stable closed-loop eigenvalues go inside the unit circle).
"""

from __future__ import annotations

import numpy as np

_MAX_ITER = 64  # A_k ~ Ac^(2^k): 64 doublings reach a spectral radius of 1 - 1e-18
_RESIDUAL = 1e-11  # relative residual the answer must meet


def _sym(X: np.ndarray) -> np.ndarray:
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def _iterate(A: np.ndarray, G: np.ndarray, H: np.ndarray) -> np.ndarray | None:
    """H_k of the doubling from (A_0, G_0, H_0) (J, n, n) to its fixed point, or None."""
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging run ends in None
        return _doubled(A, G, H)


def _doubled(A: np.ndarray, G: np.ndarray, H: np.ndarray) -> np.ndarray | None:
    n = A.shape[-1]
    eye = np.eye(n)
    for _ in range(_MAX_ITER):
        W = eye + G @ H
        try:
            V = np.linalg.solve(W, np.concatenate([A, G], axis=-1))
        except np.linalg.LinAlgError:
            return None
        V1, V2 = V[..., :n], V[..., n:]
        At = np.swapaxes(A, -1, -2)
        H_new = H + At @ H @ V1
        G = G + A @ V2 @ At
        A = A @ V1
        if not np.all(np.isfinite(H_new)):
            return None
        change = np.abs(H_new - H).max(axis=(-1, -2))
        H = _sym(H_new)
        if np.all(change <= 1e-15 * np.abs(H).max(axis=(-1, -2))):
            return H
    return None


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Stabilizing X of A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0 per axis
    (A (J, n, n), B (J, n, m), Q (J, n, n), R (J, m, m)); None where the doubling does not
    give it (no convergence, closed loop not stable, residual too large)."""
    G = B @ np.linalg.solve(R, np.swapaxes(B, -1, -2))
    X = _iterate(A.copy(), _sym(G), _sym(Q))
    if X is None:
        return None
    Bt = np.swapaxes(B, -1, -2)
    K = np.linalg.solve(R + Bt @ X @ B, Bt @ X @ A)
    Ac = A - B @ K
    if not np.all(np.abs(np.linalg.eigvals(Ac)) < 1.0):
        return None
    res = np.swapaxes(A, -1, -2) @ X @ Ac - X + Q
    if not _small(res, X, Q):
        return None
    return X


def care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Stabilizing X of A^T X + X A - X B R^-1 B^T X + Q = 0 per axis, as dare."""
    n = A.shape[-1]
    G = _sym(B @ np.linalg.solve(R, np.swapaxes(B, -1, -2)))
    H = _sym(Q)
    eye = np.eye(n)
    # the shift: about the closed loop's speed (for the double integrator |lambda|^4 = q/p),
    # and beyond A's own eigenvalues so that A - gamma I is invertible
    nA = np.linalg.norm(A, axis=(-1, -2))
    gam = np.maximum(2.0 * nA, np.sqrt(np.sqrt(np.linalg.norm(G, axis=(-1, -2))
                                               * np.linalg.norm(H, axis=(-1, -2)))))
    gam = np.where(gam > 0.0, gam, 1.0)[:, None, None]
    Ag = A - gam * eye
    try:
        AgiG = np.linalg.solve(Ag, G)  # A_g^-1 G
        Wg = np.swapaxes(Ag, -1, -2) + H @ AgiG  # A_g^T + H A_g^-1 G
        Vg = np.swapaxes(Wg, -1, -2)  # A_g + G A_g^-T H
        A0 = eye + 2.0 * gam * np.linalg.inv(Vg)
        G0 = 2.0 * gam * np.swapaxes(np.linalg.solve(Vg, np.swapaxes(AgiG, -1, -2)), -1, -2)
        H0 = 2.0 * gam * np.linalg.solve(Wg, H @ np.linalg.inv(Ag))
    except np.linalg.LinAlgError:
        return None
    if not (np.all(np.isfinite(A0)) and np.all(np.isfinite(G0)) and np.all(np.isfinite(H0))):
        return None
    X = _iterate(A0, _sym(G0), _sym(H0))
    if X is None:
        return None
    Ac = A - G @ X
    if not np.all(np.linalg.eigvals(Ac).real < 0.0):
        return None
    res = np.swapaxes(A, -1, -2) @ X + X @ A - X @ G @ X + H
    if not _small(res, X @ A, Q, X @ G @ X):
        return None
    return X


def _small(res: np.ndarray, *terms: np.ndarray) -> bool:
    """|res| within _RESIDUAL of the largest of the equation's terms, per axis."""
    scale = np.max([np.abs(t).max(axis=(-1, -2)) for t in terms], axis=0)
    return bool(np.all(np.abs(res).max(axis=(-1, -2)) <= _RESIDUAL * np.maximum(scale, 1e-300)))


def stein(A: np.ndarray, S: np.ndarray) -> np.ndarray | None:
    """L = A L A^T + S per axis (spectral radius of A < 1) by doubling the series
    sum A^k S (A^T)^k; None if it does not converge."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _series(A, S)


def _series(A: np.ndarray, S: np.ndarray) -> np.ndarray | None:
    L = S.copy()
    P = A.copy()
    for _ in range(_MAX_ITER):
        inc = P @ L @ np.swapaxes(P, -1, -2)
        L = L + inc
        if not np.all(np.isfinite(L)):
            return None
        if np.all(np.abs(inc).max(axis=(-1, -2)) <= 1e-17 * np.abs(L).max(axis=(-1, -2))):
            return _sym(L)
        P = P @ P
    return None


def lyapunov(Ac: np.ndarray, S: np.ndarray) -> np.ndarray | None:
    """W of Ac W + W Ac^T + S = 0 per axis (Ac stable), through the Cayley transform
    W = F W F^T + 2 gamma U S U^T, U = (Ac - gamma I)^-1, F = U (Ac + gamma I), solved by stein;
    None if that fails or leaves a residual."""
    n = Ac.shape[-1]
    eye = np.eye(n)
    gam = np.linalg.norm(Ac, axis=(-1, -2))
    gam = np.where(gam > 0.0, gam, 1.0)[:, None, None]
    try:
        U = np.linalg.inv(Ac - gam * eye)
    except np.linalg.LinAlgError:
        return None
    W = stein(U @ (Ac + gam * eye), 2.0 * gam * U @ S @ np.swapaxes(U, -1, -2))
    if W is None:
        return None
    res = Ac @ W + W @ np.swapaxes(Ac, -1, -2) + S
    return W if _small(res, Ac @ W, S) else None
